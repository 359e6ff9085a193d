//! The Verlet list on the device, a pass above the kernels: [`GpuList`] owns the
//! list's kernel ([`neighbours`]: check, decide, settle, build), the counting sort's
//! kernels a rebuild runs on the list's grid ([`super::kernels::hash`],
//! [`super::kernels::prefix_sum`], [`super::kernels::scatter`]), their bind groups and
//! the list's buffers. The solver ([`super::solver`]) records its passes. With a held
//! field the sort moves the held forces too (the kernels' held variants).

use super::buffers::{Buffers, ParticleSet};
use super::context::GpuContext;
use super::kernels::forces::{ForcesKernel, ListBindings};
use super::kernels::hash::HashKernel;
use super::kernels::neighbours::{self, NeighboursKernel};
use super::kernels::prefix_sum::{PrefixSum, ScanPlan};
use super::kernels::scatter::ScatterKernel;
use crate::backend::error::GpuError;
use crate::world::World;

/// The Verlet list's kernels, bind groups and buffers ([`neighbours`]); the
/// counting sort's kernels are the rebuild's alone.
pub struct GpuList {
    pub(super) kernel: NeighboursKernel,
    pub(super) hash: HashKernel,
    pub(super) scan: PrefixSum,
    pub(super) scatter: ScatterKernel,
    /// `check`, `settle`, `copy_back` and `build` (`counts` unused: a placeholder).
    pub(super) bg: wgpu::BindGroup,
    /// `decide` (`args` = the indirect arguments).
    pub(super) bg_decide: wgpu::BindGroup,
    /// `clear` of the list grid's counts.
    pub(super) bg_clear_list: wgpu::BindGroup,
    /// The hash of set 0 on the list grid.
    pub(super) bg_hash: wgpu::BindGroup,
    pub(super) scan_plan: ScanPlan,
    /// The scatter of set 0 into set 1 on the list grid.
    pub(super) bg_scatter: wgpu::BindGroup,
    /// The list grid's bucket starts (`list buckets + 1`).
    pub(super) starts: wgpu::Buffer,
    pub(super) bg_forces: wgpu::BindGroup,
    pub(super) args: wgpu::Buffer,
    pub(super) flags: wgpu::Buffer,
    pub(super) list: wgpu::Buffer,
    pub(super) count: wgpu::Buffer,
    pub(super) list_buckets: u32,
    pub(super) slots: u32,
    /// Dispatches of a rebuild (the last one is the build).
    pub(super) dispatches: u64,
}

impl GpuList {
    /// The list's kernels and bind groups on the plan's `buffers` (set 0 the state,
    /// set 1 the reference); writes its parameters and raises the rebuild flag (the
    /// first substep builds).
    pub(super) fn new(
        ctx: &GpuContext,
        world: &World,
        buffers: &Buffers,
        sets: &[ParticleSet; 2],
        forces: &ForcesKernel,
        slots: u32,
    ) -> Result<GpuList, GpuError> {
        let b = |name: &str| buffers.get(name);
        let lp = neighbours::list_sim_params(world);
        let lq = neighbours::list_params(world, slots);
        buffers.write(ctx, "list params", bytemuck::bytes_of(&lp))?;
        buffers.write(ctx, "list settings", bytemuck::bytes_of(&lq))?;
        let flags: [u32; 4] = [1, 0, 0, 0];
        buffers.write(ctx, "list flags", bytemuck::cast_slice(&flags))?;
        let (s0, s1) = (&sets[0], &sets[1]);
        let groups = s0.held_groups;
        let kernel = NeighboursKernel::new(ctx, forces.spec.multi, groups)?;
        let (hash, scan, scatter) = (
            HashKernel::new(ctx)?,
            PrefixSum::new(ctx)?,
            ScatterKernel::with_held(ctx, groups)?,
        );
        let common = |args: &'static str, counts: &str, starts: &str| {
            let mut list = vec![
                ("P", b("list params")?),
                ("Q", b("list settings")?),
                ("pos", &s0.pos),
                ("vel", &s0.vel),
                ("ent", &s0.ent),
                ("id", &s0.id),
                ("ref_pos", &s1.pos),
                ("ref_vel", &s1.vel),
                ("ref_ent", &s1.ent),
                ("ref_id", &s1.id),
                ("list_starts", b(starts)?),
                ("list", b("list")?),
                ("list_count", b("list count")?),
                ("rules", b("rules")?),
                ("flags", b("list flags")?),
                ("args", b(args)?),
                ("args_full", b("list args full")?),
                ("counts", b(counts)?),
            ];
            list.extend(s0.held_binding("held"));
            list.extend(s1.held_binding("ref_held"));
            Ok::<_, GpuError>(list)
        };
        let bg = kernel.bind(
            ctx,
            &common("list scratch", "list placeholder", "list starts")?,
        )?;
        let bg_decide = kernel.bind(
            ctx,
            &common("list args", "list placeholder", "list starts")?,
        )?;
        let bg_clear_list = kernel.bind(
            ctx,
            &common("list scratch", "list starts", "list placeholder")?,
        )?;
        let bg_hash = hash.kernel.bind(
            ctx,
            &[
                ("P", b("list params")?),
                ("pos", &s0.pos),
                ("keys", b("keys")?),
                ("slots", b("slots")?),
                ("counts", b("list starts")?),
            ],
        )?;
        let list_buckets = lp.bucket_count;
        let scan_plan = scan.plan(
            ctx,
            b("list starts")?,
            list_buckets + 1,
            buffers,
            "list scan",
        )?;
        let sorting = [
            ("P", b("list params")?),
            ("keys", b("keys")?),
            ("slots", b("slots")?),
            ("starts", b("list starts")?),
        ];
        let bg_scatter = scatter.bind(ctx, sorting, s0, s1)?;
        let lb = ListBindings {
            l: b("list params")?,
            q: b("list settings")?,
            list: b("list")?,
            list_count: b("list count")?,
            ref_pos: &s1.pos,
            list_starts: b("list starts")?,
        };
        let bg_forces = forces.bind(
            ctx,
            b("sim params")?,
            s0,
            b("list placeholder")?,
            b("rules")?,
            b("tables")?,
            b("force")?,
            lb,
        )?;
        Ok(GpuList {
            kernel,
            hash,
            scan,
            scatter,
            bg,
            bg_decide,
            bg_clear_list,
            bg_hash,
            scan_plan,
            bg_scatter,
            starts: b("list starts")?.clone(),
            bg_forces,
            args: b("list args")?.clone(),
            flags: b("list flags")?.clone(),
            list: b("list")?.clone(),
            count: b("list count")?.clone(),
            list_buckets,
            slots,
            dispatches: neighbours::rebuild_dispatches(list_buckets),
        })
    }
}
