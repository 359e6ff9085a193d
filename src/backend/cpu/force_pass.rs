//! The force phase of [`CpuSolver`]'s substep: the Verlet list's rebuild test and
//! build, then the force pass (the scalar `ForceCtx`, or the vector kernels at the
//! solver's SIMD level: [`super::cluster`] for pair-once, [`super::vector::Rows`] for
//! gather).
//!
//! Entry points: [`CpuSolver::compute_forces`], [`CpuSolver::compute_forces_listed`],
//! [`CpuSolver::rebuild_list`].

use super::pair::{ForceCtx, f32x3};
use super::{CpuSolver, VECTOR_CHUNK, cluster, vector};
use crate::backend::solver::PairMode;
use crate::backend::verlet::{self, NeighbourList};
use crate::model::forces::{ForceEval, NO_FUNCTION};
use crate::model::real::Real;
use rayon::prelude::*;

impl<T: Real> CpuSolver<T> {
    /// Pass 5: forces on every particle into `acc` by the per-substep search of the
    /// grid. Requires [`Self::sort`] first (it walks the last sort's bucket starts).
    pub fn compute_forces(&mut self) {
        self.forces(false);
    }

    /// Pass 5 through the Verlet list: rebuilds it (sort by the list's grid, then the
    /// list) when it is invalid or some particle has moved half the skin since its
    /// build, then the forces on every particle into `acc` — the same pairs as
    /// [`Self::sort`] + [`Self::compute_forces`], summed in another order.
    pub fn compute_forces_listed(&mut self) {
        let limit = 0.5 * self.skin * verlet::REBUILD_MARGIN;
        // Never NaN: a NaN displacement counts as infinite. Measured by the last
        // integration where it could (no dynamic body places particles after it).
        let moved2 = self
            .moved2
            .take()
            .unwrap_or_else(|| verlet::max_displacement2(&self.pos, &self.pos2));
        if !self.list_valid || moved2 >= limit * limit || self.built_clusters != self.clustered() {
            self.rebuild_list();
        }
        self.forces(true);
    }

    /// Builds the list: sorts the state by the list's grid (cells of the cut-off plus
    /// the skin; the state stays in this order while the list lives, so that rows are
    /// read in order and candidates lie near; the sort's bucket starts are the GPU's at
    /// the same build), then lists the pairs.
    pub fn rebuild_list(&mut self) {
        let g = self.list_grid;
        // The cluster pass's packed state and forces are made again after the build:
        // freed first, so that they never meet the sort's second buffers.
        self.clusters.free_scratch();
        self.sort_by(g);
        // The sorts' second buffers are needed again only at the next rebuild: freed
        // meanwhile (`pos2` becomes the list's reference positions below).
        self.vel2 = Vec::new();
        self.id2 = Vec::new();
        self.ent2 = Vec::new();
        let rules = &self.world.rules;
        let half = self.options.pair_mode == PairMode::PairOnce;
        let pos = &self.pos;
        let ent = &self.ent;
        let multi = rules.entity_count > 1;
        let keep = |i: usize, j: usize| {
            let r = if multi {
                &rules.rules[(ent[i] * rules.entity_count + ent[j]) as usize]
            } else {
                &rules.rules[0]
            };
            r.function != NO_FUNCTION
        };
        let radius = rules.max_cutoff + self.skin;
        let converted: Vec<[f32; 3]>;
        let positions: &[[f32; 3]] =
            match (pos as &dyn std::any::Any).downcast_ref::<Vec<[f32; 3]>>() {
                Some(p) => p,
                None => {
                    converted = pos.iter().map(|p| f32x3(*p)).collect();
                    &converted
                }
            };
        self.built_clusters = self.clustered();
        if self.built_clusters {
            self.list = NeighbourList::default();
            self.clusters
                .build(&g, self.sort.starts(), positions, radius, self.level);
        } else {
            self.clusters.clear();
            self.list.build(
                &g,
                self.sort.starts(),
                positions,
                radius,
                half,
                keep,
                self.level,
            );
        }
        self.pos2.clone_from(&self.pos);
        self.moved2 = None;
        self.list_valid = true;
        self.rebuilds += 1;
    }

    fn forces(&mut self, listed: bool) {
        let n = self.pos.len();
        self.force.resize(n, [T::zero(); 3]);
        if self.world.rules.functions.is_empty() {
            self.force.iter_mut().for_each(|a| *a = [T::zero(); 3]);
            return;
        }
        let visc = self.world.rules.any_viscosity();
        let damp = self.world.rules.any_damping();
        if listed && self.simd_forces(visc, damp) {
            return;
        }
        let rules = &self.world.rules;
        let multi = rules.entity_count > 1;
        let ctx = ForceCtx {
            pos: &self.pos,
            vel: &self.vel,
            id: &self.id,
            ent: &self.ent,
            starts: self.sort.starts(),
            grid: self.world.grid,
            rules: &rules.rules,
            entity_count: rules.entity_count,
            tables: &rules.tables.values,
            functions: &rules.functions,
            analytic: self.world.force_eval == ForceEval::Analytic,
            max_cutoff2: T::of(rules.max_cutoff * rules.max_cutoff),
            list: if listed { Some(&self.list) } else { None },
        };
        let acc = &mut self.force;
        macro_rules! dispatch {
            ($m:literal, $v:literal, $d:literal) => {
                match self.options.pair_mode {
                    PairMode::Gather => ctx.gather::<$m, $v, $d>(acc),
                    PairMode::PairOnce => ctx.pair_once::<$m, $v, $d>(&mut self.buffers, acc),
                }
            };
        }
        match (multi, visc, damp) {
            (false, false, false) => dispatch!(false, false, false),
            (false, true, false) => dispatch!(false, true, false),
            (false, _, true) => dispatch!(false, true, true),
            (true, false, false) => dispatch!(true, false, false),
            (true, true, false) => dispatch!(true, true, false),
            (true, false, true) => dispatch!(true, false, true),
            (true, true, true) => dispatch!(true, true, true),
        }
    }

    /// The listed force pass with the vector kernels when it applies (`f32`, one
    /// entity, sampled tables, a vector level): pair-once over the cluster pairs of
    /// [`cluster`], gather over the particle rows ([`vector::Rows`]); `false` where it
    /// does not (the scalar pass runs instead).
    fn simd_forces(&mut self, visc: bool, damp: bool) -> bool {
        use std::any::Any;
        let rules = &self.world.rules;
        if !self.vectorised()
            || (self.options.pair_mode == PairMode::PairOnce && !self.built_clusters)
        {
            return false;
        }
        let (Some(pos), Some(vel), Some(acc)) = (
            (&self.pos as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (&self.vel as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (&mut self.force as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>(),
        ) else {
            return false;
        };
        let max_cutoff2 = (rules.max_cutoff * rules.max_cutoff) as f32;
        let rule = &rules.rules[0];
        let tables = &rules.tables.values;
        let (id, level) = (&self.id, self.level);
        match self.options.pair_mode {
            PairMode::PairOnce => {
                let pass = cluster::Pass {
                    rule,
                    max_cutoff2,
                    tables,
                    level,
                };
                let (c, parts) = (&mut self.clusters, self.buffers.len() + 1);
                match (visc, damp) {
                    (false, false) => c.forces::<false, false>(pos, vel, id, &pass, parts, acc),
                    (true, false) => c.forces::<true, false>(pos, vel, id, &pass, parts, acc),
                    (false, true) => c.forces::<false, true>(pos, vel, id, &pass, parts, acc),
                    (true, true) => c.forces::<true, true>(pos, vel, id, &pass, parts, acc),
                }
            }
            PairMode::Gather => {
                let rows = vector::Rows {
                    pos,
                    vel,
                    id,
                    offsets: self.list.offsets(),
                    neighbours: self.list.neighbours(),
                    rule,
                    max_cutoff2,
                    tables,
                };
                acc.par_chunks_mut(VECTOR_CHUNK)
                    .enumerate()
                    .for_each(|(c, out)| {
                        let lo = c * VECTOR_CHUNK;
                        let ran = match (visc, damp) {
                            (false, false) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<false, false> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (true, false) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<true, false> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (false, true) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<false, true> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                            (true, true) => crate::simd::dispatch(
                                level,
                                vector::RowsRun::<true, true> {
                                    rows: &rows,
                                    lo,
                                    out,
                                },
                            ),
                        };
                        ran.expect("set_level keeps a level this machine runs");
                    });
            }
        }
        true
    }
}
