//! Snapshot read-back of the [`GpuSolver`]: a requested frame's positions, velocities
//! and ids are copied into one of two staging buffers and mapped asynchronously
//! ([`GpuSolver::request`]), so recording never stalls the device; taken
//! ([`GpuSolver::take_one`]), the mapped bytes are put back into scene order, with each
//! dynamic body's particles where the body was when the frame was requested.

use super::GpuSolver;
use crate::backend::gpu::GpuError;
use crate::backend::solver::Snapshot;
use bytemuck::cast_slice;
use std::sync::{Arc, Mutex};

type MapResult = Arc<Mutex<Option<Result<(), wgpu::BufferAsyncError>>>>;

pub(super) struct Pending {
    slot: usize,
    frame: u32,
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
struct BodySnapshot {
    states: Vec<crate::backend::rigid_pass::BodyState>,
    particles: Vec<BodyParticles>,
}

impl GpuSolver {
    fn body_snapshot(&self) -> BodySnapshot {
        let Some(b) = &self.bodies else {
            return BodySnapshot {
                states: self
                    .world
                    .bodies
                    .iter()
                    .map(|b| crate::backend::rigid_pass::BodyState::of(&b.body))
                    .collect(),
                particles: Vec::new(),
            };
        };
        let particles = self
            .world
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

    /// Waits for the oldest pending snapshot and moves it to `ready`.
    fn finish_oldest(&mut self) -> Result<(), GpuError> {
        let Some(p) = self.pending.pop_front() else {
            return Ok(());
        };
        let mut state = p.done.lock().ok().and_then(|mut d| d.take());
        if state.is_none() {
            self.ctx.wait_for(p.submission.clone())?;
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
        let s = self.convert(p.slot, p.frame, p.bodies)?;
        self.busy[p.slot] = false;
        self.ready.push(s);
        Ok(())
    }

    fn convert(&self, slot: usize, frame: u32, bodies: BodySnapshot) -> Result<Snapshot, GpuError> {
        let n = self.n as usize;
        let buf = &self.staging[slot];
        let mut positions = vec![[0.0; 3]; n];
        let mut velocities = vec![[0.0; 3]; n];
        {
            let view = buf
                .slice(..)
                .get_mapped_range()
                .map_err(|e| GpuError::Validation(e.to_string()))?;
            let bytes: &[u8] = &view;
            let pos: &[[f32; 4]] = cast_slice(&bytes[..n * 16]);
            let vel: &[[f32; 4]] = cast_slice(&bytes[n * 16..n * 32]);
            let id: &[u32] = cast_slice(&bytes[n * 32..n * 36]);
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
        }
        buf.unmap();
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

    pub(super) fn request(&mut self, frame: u32) -> Result<(), GpuError> {
        let slot = match self.busy.iter().position(|b| !b) {
            Some(s) => s,
            None => {
                self.finish_oldest()?;
                match self.busy.iter().position(|b| !b) {
                    Some(s) => s,
                    None => return Err(GpuError::Validation("no free staging buffer".into())),
                }
            }
        };
        let n = self.n as u64;
        let set = &self.sets[0];
        let dst = &self.staging[slot];
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("snapshot"),
            });
        if n > 0 {
            enc.copy_buffer_to_buffer(&set.pos, 0, dst, 0, n * 16);
            enc.copy_buffer_to_buffer(&set.vel, 0, dst, n * 16, n * 16);
            enc.copy_buffer_to_buffer(&set.id, 0, dst, n * 32, n * 4);
        }
        let submission = self.ctx.queue.submit([enc.finish()]);
        let done: MapResult = Arc::new(Mutex::new(None));
        let d = done.clone();
        dst.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            if let Ok(mut g) = d.lock() {
                *g = Some(r);
            }
        });
        self.busy[slot] = true;
        let bodies = self.body_snapshot();
        self.pending.push_back(Pending {
            slot,
            frame,
            bodies,
            done,
            submission,
        });
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        self.ctx.check()
    }

    /// The oldest requested snapshot if it is read back (with `wait`, waited for): a
    /// snapshot is converted from its staging buffer only when it is taken (unless a
    /// request needed its buffer first).
    pub(super) fn take_one(&mut self, wait: bool) -> Result<Option<Snapshot>, GpuError> {
        if self.ready.is_empty() {
            let _ = self.ctx.device.poll(wgpu::PollType::Poll);
            if let Some(p) = self.pending.front() {
                let ready = p.done.lock().map(|d| d.is_some()).unwrap_or(true);
                if ready || wait {
                    self.finish_oldest()?;
                }
            }
        }
        self.ctx.check()?;
        Ok((!self.ready.is_empty()).then(|| self.ready.remove(0)))
    }
}
