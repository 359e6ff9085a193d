//! `softsub check`'s "will it stand" lines: [`print_standing`], from
//! [`crate::analysis::standing`].

use crate::analysis::standing::{
    MAX_REMEDY_FACTOR, SHEAR_FACTOR, STAND_FACTOR, SURE_FACTOR, Verdict, assess, remedies,
};
use crate::world::{Integrator, World};

/// Prints, for every fluid under gravity, how much of the weight above its base plane
/// the base carries, a warning naming what to change for each fluid that will slump,
/// and a milder one for a marginal fluid. Returns how many will slump.
pub fn print_standing(world: &World, integrator: Integrator) -> usize {
    let mut slumping = 0;
    for s in &assess(world) {
        println!(
            "  standing `{}`: {:.3} tall at spacing {:.3}; its base carries {:.2}× and resists a shear of {:.2}× the weight above it ({:.3e} force units; it needs {STAND_FACTOR}× and {SHEAR_FACTOR}×; the tallest block of this cross-section it holds is about {:.3})",
            s.fluid,
            s.height,
            s.spacing,
            s.ratio().max(0.0),
            s.shear_ratio().max(0.0),
            s.weight,
            s.tallest()
        );
        match s.verdict() {
            Verdict::Stands => continue,
            Verdict::Marginal => {
                println!(
                    "  warning: `{}` may sag under its own weight: it resists a shear of {:.2}× the weight above its base, within the estimate's uncertainty ({SHEAR_FACTOR}× to {SURE_FACTOR}×, where measured blocks went both ways); a higher Amplitude (with MaximumForce) or a lower block makes it sure",
                    s.fluid,
                    s.shear_ratio()
                );
                continue;
            }
            Verdict::Slumps => {}
        }
        slumping += 1;
        let fixes: Vec<String> = remedies(world, s.index, integrator)
            .iter()
            .map(|r| format!("{} (then --substeps {})", r.change, r.substeps))
            .collect();
        let advice = if fixes.is_empty() {
            format!(
                "no single change of its force function within {MAX_REMEDY_FACTOR}× makes it stand"
            )
        } else {
            format!("to stand, one of: {}", fixes.join("; or "))
        };
        println!(
            "  warning: `{}` will slump under its own weight{} (a substance meant to flow may ignore this); {advice}",
            s.fluid,
            if s.shear_ratio() < SHEAR_FACTOR {
                format!(
                    ": its packing resists a shear of {:.2}× its weight, it needs {SHEAR_FACTOR}×",
                    s.shear_ratio().max(0.0)
                )
            } else {
                format!(
                    ": its base carries {:.2}× the weight above it, it needs {STAND_FACTOR}×",
                    s.ratio()
                )
            }
        );
    }
    slumping
}
