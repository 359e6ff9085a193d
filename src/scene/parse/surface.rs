//! Pass 2, the `<Surface>` element of a `<Fluid>` (issue 10): its attributes (defaults
//! left as `None`, resolved by `softsub::surface`), and the generators' common `Spacing`.

use super::attrs::{Attrs, packing};
use super::error::Result;
use super::source::Source;
use super::tree::Node;
use crate::scene::desc::SurfaceDesc;

/// The fluid's `<Surface>`, and the generators' common `Spacing` when every particle comes
/// from generators (`from_text == 0`) sharing one.
pub(super) fn build_surface(src: &Source, fluid: &Node, from_text: usize) -> Result<SurfaceDesc> {
    let mut out = SurfaceDesc::default();
    if let Some(node) = fluid.children.iter().find(|c| c.name == "Surface") {
        let a = Attrs::new(src, node)?;
        out.radius = a.opt_f64("Radius")?;
        out.cell_size = a.opt_f64("CellSize")?;
        let threshold = a.f64("Threshold")?;
        if threshold <= 0.0 || threshold >= 1.0 {
            return Err(a.err("Threshold", "must be in (0, 1), both ends excluded"));
        }
        out.threshold = Some(threshold);
        out.volume_control = Some(a.bool("VolumeControl")?);
    }
    // The edge of one particle's share of the volume (`Packing::volume_edge`).
    let mut spacings = Vec::new();
    for g in fluid
        .children
        .iter()
        .filter(|c| matches!(c.name.as_str(), "Box" | "Sphere" | "Mesh"))
    {
        let attrs = Attrs::new(src, g)?;
        spacings.push(packing(&attrs)?.volume_edge(attrs.f64("Spacing")?));
    }
    if from_text == 0 && !spacings.is_empty() && spacings.iter().all(|&s| s == spacings[0]) {
        out.lattice_spacing = Some(spacings[0]);
    }
    Ok(out)
}
