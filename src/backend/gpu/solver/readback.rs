//! Snapshot read-back of the GPU solver ([`Readback`], below
//! [`super::GpuSolver`], which owns one): a requested frame's positions, velocities and
//! ids are copied into one of two staging buffers and mapped asynchronously
//! ([`Readback::request`]), so recording never stalls the device; taken
//! ([`Readback::take_one`]), the mapped bytes are put back into scene order, with each
//! dynamic body's particles where the body was when the frame was requested
//! ([`body_snapshot`]).

use crate::backend::error::GpuError;
use crate::backend::gpu::bodies::GpuBodies;
use crate::backend::gpu::buffers::ParticleSet;
use crate::backend::gpu::context::GpuContext;
use crate::backend::solver::Snapshot;
use crate::world::World;
use bytemuck::cast_slice;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

type MapResult = Arc<Mutex<Option<Result<(), wgpu::BufferAsyncError>>>>;

/// The two staging buffers, the snapshots being read back and those read.
pub(super) struct Readback {
    staging: [wgpu::Buffer; 2],
    busy: [bool; 2],
    pending: VecDeque<Pending>,
    ready: Vec<Snapshot>,
}

/// A requested snapshot being read back into staging buffer `slot`.
struct Pending {
    slot: usize,
    frame: u32,
    /// Particles copied (the live count when it was requested).
    n: usize,
    /// A pouring run's: the live particles by ascending id, not by id in place.
    live: bool,
    bodies: BodySnapshot,
    done: MapResult,
    submission: wgpu::SubmissionIndex,
}

/// A dynamic body's first particle id and its particles' positions and velocities.
type BodyParticles = (usize, Vec<[f64; 3]>, Vec<[f64; 3]>);

/// The bodies at the moment a snapshot was requested: their states and, per dynamic
/// body, its particles where the body is then (the device holds them where they were
/// placed at the start of the last substep).
#[derive(Default)]
pub(super) struct BodySnapshot {
    states: Vec<crate::backend::rigid_pass::BodyState>,
    particles: Vec<BodyParticles>,
}

/// The bodies of `world` now: with dynamic bodies, from their pass `bodies`.
pub(super) fn body_snapshot(world: &World, bodies: Option<&GpuBodies>) -> BodySnapshot {
    let Some(b) = bodies else {
        return BodySnapshot {
            states: world
                .bodies
                .iter()
                .map(|b| crate::backend::rigid_pass::BodyState::of(&b.body))
                .collect(),
            particles: Vec::new(),
        };
    };
    let particles = world
        .bodies
        .iter()
        .zip(b.rigid.bodies())
        .filter(|(_, body)| body.is_dynamic)
        .map(|(init, body)| {
            let pts = body.world_points();
            let vel = pts
                .iter()
                .map(|p| body.velocity_at(*p).to_array())
                .collect();
            (
                init.first as usize,
                pts.iter().map(|p| p.to_array()).collect(),
                vel,
            )
        })
        .collect();
    BodySnapshot {
        states: b.rigid.states(),
        particles,
    }
}

impl Readback {
    /// Read-back through the two `staging` buffers (each
    /// [`crate::backend::gpu::plan::SNAPSHOT_BYTES_PER_PARTICLE`] × particles).
    pub(super) fn new(staging: [wgpu::Buffer; 2]) -> Readback {
        Readback {
            staging,
            busy: [false; 2],
            pending: VecDeque::new(),
            ready: Vec::new(),
        }
    }

    /// Waits for the oldest pending snapshot and moves it to `ready`.
    fn finish_oldest(&mut self, ctx: &GpuContext) -> Result<(), GpuError> {
        let Some(p) = self.pending.pop_front() else {
            return Ok(());
        };
        let mut state = p.done.lock().ok().and_then(|mut d| d.take());
        if state.is_none() {
            ctx.wait_for(p.submission.clone())?;
            state = p.done.lock().ok().and_then(|mut d| d.take());
        }
        match state {
            Some(Ok(())) => {}
            Some(Err(e)) => {
                return Err(GpuError::DeviceLost(format!(
                    "reading a snapshot back: {e}"
                )));
            }
            None => {
                return Err(GpuError::DeviceLost(
                    "a snapshot's read-back never completed".into(),
                ));
            }
        }
        let s = if p.live {
            self.convert_live(p.slot, p.frame, p.bodies, p.n)?
        } else {
            self.convert(p.slot, p.frame, p.bodies, p.n)?
        };
        self.busy[p.slot] = false;
        self.ready.push(s);
        Ok(())
    }

    /// Hands `read` the `n` positions, velocities and ids of mapped staging buffer
    /// `slot`, then unmaps it.
    fn with_mapped<T>(
        &self,
        slot: usize,
        n: usize,
        read: impl FnOnce(&[[f32; 4]], &[[f32; 4]], &[u32]) -> T,
    ) -> Result<T, GpuError> {
        let buf = &self.staging[slot];
        let out = {
            let view = buf
                .slice(..)
                .get_mapped_range()
                .map_err(|e| GpuError::Validation(e.to_string()))?;
            let bytes: &[u8] = &view;
            read(
                cast_slice(&bytes[..n * 16]),
                cast_slice(&bytes[n * 16..n * 32]),
                cast_slice(&bytes[n * 32..n * 36]),
            )
        };
        buf.unmap();
        Ok(out)
    }

    /// A pouring run's snapshot: the `n` live particles by ascending id
    /// ([`Snapshot::live`]'s ids; the solver fills in their entities).
    fn convert_live(
        &self,
        slot: usize,
        frame: u32,
        bodies: BodySnapshot,
        n: usize,
    ) -> Result<Snapshot, GpuError> {
        let (mut positions, mut velocities, ids) = self.with_mapped(slot, n, |pos, vel, id| {
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_unstable_by_key(|&k| id[k]);
            let f = |a: &[f32; 4]| [a[0] as f64, a[1] as f64, a[2] as f64];
            (
                order.iter().map(|&k| f(&pos[k])).collect::<Vec<_>>(),
                order.iter().map(|&k| f(&vel[k])).collect::<Vec<_>>(),
                order.iter().map(|&k| id[k]).collect::<Vec<_>>(),
            )
        })?;
        if ids.windows(2).any(|w| w[0] == w[1]) {
            return Err(GpuError::Validation(
                "snapshot: a particle id appears twice (corrupt device state)".into(),
            ));
        }
        // Dynamic bodies' particles (the scene's ids, never removed) where their
        // bodies are now.
        for (first, p, v) in bodies.particles {
            for (k, (p, v)) in p.into_iter().zip(v).enumerate() {
                if let Ok(at) = ids.binary_search(&((first + k) as u32)) {
                    positions[at] = p;
                    velocities[at] = v;
                }
            }
        }
        Ok(Snapshot {
            frame,
            positions,
            velocities,
            bodies: bodies.states,
            live: Some(crate::backend::solver::LiveParticles {
                ids,
                entities: Vec::new(),
            }),
        })
    }

    fn convert(
        &self,
        slot: usize,
        frame: u32,
        bodies: BodySnapshot,
        n: usize,
    ) -> Result<Snapshot, GpuError> {
        let mut positions = vec![[0.0; 3]; n];
        let mut velocities = vec![[0.0; 3]; n];
        self.with_mapped(slot, n, |pos, vel, id| {
            for k in 0..n {
                let i = id[k] as usize;
                if i >= n {
                    return Err(GpuError::Validation(format!(
                        "snapshot: particle id {i} out of range (corrupt device state)"
                    )));
                }
                positions[i] = [pos[k][0] as f64, pos[k][1] as f64, pos[k][2] as f64];
                velocities[i] = [vel[k][0] as f64, vel[k][1] as f64, vel[k][2] as f64];
            }
            Ok(())
        })??;
        // Dynamic bodies' particles where their bodies are now.
        for (first, p, v) in bodies.particles {
            for (k, (p, v)) in p.into_iter().zip(v).enumerate() {
                if let (Some(x), Some(u)) =
                    (positions.get_mut(first + k), velocities.get_mut(first + k))
                {
                    *x = p;
                    *u = v;
                }
            }
        }
        Ok(Snapshot {
            frame,
            positions,
            velocities,
            bodies: bodies.states,
            live: None,
        })
    }

    /// Copies the `n` particles of `set` (the state) into a free staging buffer
    /// (waiting for the oldest pending snapshot if none is free) and maps it, as frame
    /// `frame` with the `bodies` of that moment; `live`: a pouring run's (see
    /// [`Snapshot::live`]).
    pub(super) fn request(
        &mut self,
        ctx: &GpuContext,
        set: &ParticleSet,
        n: u32,
        live: bool,
        frame: u32,
        bodies: BodySnapshot,
    ) -> Result<(), GpuError> {
        let slot = match self.busy.iter().position(|b| !b) {
            Some(s) => s,
            None => {
                self.finish_oldest(ctx)?;
                match self.busy.iter().position(|b| !b) {
                    Some(s) => s,
                    None => return Err(GpuError::Validation("no free staging buffer".into())),
                }
            }
        };
        let n = n as u64;
        let dst = &self.staging[slot];
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("snapshot"),
            });
        if n > 0 {
            enc.copy_buffer_to_buffer(&set.pos, 0, dst, 0, n * 16);
            enc.copy_buffer_to_buffer(&set.vel, 0, dst, n * 16, n * 16);
            enc.copy_buffer_to_buffer(&set.id, 0, dst, n * 32, n * 4);
        }
        let submission = ctx.queue.submit([enc.finish()]);
        let done: MapResult = Arc::new(Mutex::new(None));
        let d = done.clone();
        dst.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            if let Ok(mut g) = d.lock() {
                *g = Some(r);
            }
        });
        self.busy[slot] = true;
        self.pending.push_back(Pending {
            slot,
            frame,
            n: n as usize,
            live,
            bodies,
            done,
            submission,
        });
        let _ = ctx.device.poll(wgpu::PollType::Poll);
        ctx.check()
    }

    /// The oldest requested snapshot if it is read back (with `wait`, waited for): a
    /// snapshot is converted from its staging buffer only when it is taken (unless a
    /// request needed its buffer first).
    pub(super) fn take_one(
        &mut self,
        ctx: &GpuContext,
        wait: bool,
    ) -> Result<Option<Snapshot>, GpuError> {
        if self.ready.is_empty() {
            let _ = ctx.device.poll(wgpu::PollType::Poll);
            if let Some(p) = self.pending.front() {
                let ready = p.done.lock().map(|d| d.is_some()).unwrap_or(true);
                if ready || wait {
                    self.finish_oldest(ctx)?;
                }
            }
        }
        ctx.check()?;
        Ok((!self.ready.is_empty()).then(|| self.ready.remove(0)))
    }
}
