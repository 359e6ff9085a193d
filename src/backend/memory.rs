//! What a backend will allocate, estimated before it does: [`memory_estimate`] (the CPU
//! backend, its Verlet list included), [`available_memory`], and [`check_memory`] (refuse a world that would not
//! fit).

use crate::backend::solver::{PairMode, Precision, SolverOptions};
use crate::world::World;

/// Bytes a backend allocates for a world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// Bytes per particle.
    pub per_particle: usize,
    /// Bytes independent of the particle count (tables, rules, grid buckets).
    pub fixed: usize,
    pub particles: usize,
}

impl MemoryEstimate {
    pub fn total(&self) -> u64 {
        self.per_particle as u64 * self.particles as u64 + self.fixed as u64
    }
}

/// What the CPU backend will allocate (state, double buffers, scratch, snapshots aside).
pub fn memory_estimate(world: &World, options: &SolverOptions) -> MemoryEstimate {
    let real = match options.precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    let threads = rayon::current_num_threads().max(1);
    // pos, vel and their sort buffers; force; id, entity and their sort buffers; key, order.
    let mut per = 3 * real * 5 + 4 * 4 + 4 * 2;
    if options.pair_mode == PairMode::PairOnce {
        per += 3 * real * threads;
    }
    if !world.has_dynamic_bodies() {
        // The Verlet list: row offsets, the row of each particle and the candidates
        // within the cut-off plus the
        // skin (counted on a sample of the initial state, 25 % headroom for
        // compression); its reference positions reuse the sort's position buffer.
        let half = options.pair_mode == PairMode::PairOnce;
        let candidates = crate::backend::verlet::estimated_candidates(world, half);
        per += 8 + (candidates * 1.25 * 4.0).ceil() as usize;
    }
    MemoryEstimate {
        per_particle: per,
        fixed: world.fixed_bytes(),
        particles: world.particle_count(),
    }
}

/// Memory this machine has available (bytes), from `/proc/meminfo`'s `MemAvailable`.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Refuses a world whose CPU state would not fit in the available memory, before any
/// of it is allocated.
pub fn check_memory(
    world: &World,
    options: &SolverOptions,
) -> Result<(), crate::world::WorldError> {
    let est = memory_estimate(world, options);
    if let Some(avail) = available_memory()
        && est.total() > avail
    {
        return Err(crate::world::WorldError::TooLarge {
            scene: world.scene.name.clone(),
            backend: "cpu".into(),
            particles: est.particles,
            per_particle: est.per_particle,
            fixed: est.fixed,
            needed: est.total(),
            limit: avail,
            rule: "the memory this machine has available (MemAvailable)".into(),
        });
    }
    Ok(())
}
