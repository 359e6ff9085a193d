//! What a world looks like, independent of the frame: a colour and radius per entity,
//! the floor, the container, the objects' meshes; and [`RenderScene::frame`], which
//! turns one [`FrameRecord`] into the renderer's instance data ([`FrameData`]).
//!
//! Entry points: [`RenderScene::new`], [`RenderScene::frame`], [`RenderScene::bounds`].
//! Without an `<Environment>` there is no floor and no container to draw (the spec's
//! floor `y = 0` is the container's).

use super::RenderError;
use crate::output::FrameRecord;
use crate::world::World;
use glam::{DQuat, DVec3, Mat4};

/// One entity's look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Linear RGB in [0, 1] (the fluid's or the object's `Colour`).
    pub colour: [f32; 3],
    /// Sphere radius (length): `ParticleSize / 2` for a fluid; 0 for an object (its
    /// particles are not drawn; its mesh is).
    pub radius: f32,
}

/// One object's mesh as flat-shaded triangles, object space, unscaled.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyMesh {
    pub name: String,
    /// Three vertices per triangle: position then face normal.
    pub vertices: Vec<[f32; 6]>,
}

/// The frame-independent part of a preview.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderScene {
    pub name: String,
    /// Per entity (fluids in scene order, then objects).
    pub materials: Vec<Material>,
    /// Fluid names in scene order (entity index = position here).
    pub fluid_names: Vec<String>,
    /// Meshes, one per object in scene order.
    pub bodies: Vec<BodyMesh>,
    /// The container box, when the scene has one (length).
    pub container: Option<([f64; 3], [f64; 3])>,
    /// Whether the floor mirrors the scene (`Environment/@Reflective`).
    pub reflective: bool,
    /// Bounding box of the initial state's fluid particles, radii included (length).
    pub initial_bounds: Option<([f64; 3], [f64; 3])>,
}

/// One frame's instance data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameData {
    pub number: u32,
    /// Fluid particle centres (length); `w` unused.
    pub positions: Vec<[f32; 4]>,
    /// Entity index of each particle (into [`RenderScene::materials`]).
    pub entities: Vec<u32>,
    /// Object-to-world transform of each object (origin, rotation, `UniformScale`).
    pub bodies: Vec<Mat4>,
}

impl FrameData {
    /// Bounding box of the particle centres, or `None` with no particles.
    pub fn particle_bounds(&self) -> Option<(DVec3, DVec3)> {
        let mut it = self.positions.iter();
        let f = it.next()?;
        let mut lo = DVec3::new(f[0] as f64, f[1] as f64, f[2] as f64);
        let mut hi = lo;
        for p in it {
            let v = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        Some((lo, hi))
    }
}

fn flat(mesh: &crate::geometry::mesh::Mesh) -> Vec<[f32; 6]> {
    let mut out = Vec::with_capacity(mesh.triangles.len() * 3);
    for t in &mesh.triangles {
        let p = t.map(|i| DVec3::from(mesh.vertices[i as usize]));
        let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
        for v in p {
            out.push([
                v.x as f32, v.y as f32, v.z as f32, n.x as f32, n.y as f32, n.z as f32,
            ]);
        }
    }
    out
}

fn initial_bounds(world: &World) -> Option<([f64; 3], [f64; 3])> {
    let mut out: Option<(DVec3, DVec3)> = None;
    for (p, &e) in world.positions.iter().zip(&world.entity_of) {
        let Some(f) = world.scene.fluids.get(e as usize) else {
            continue;
        };
        let r = DVec3::splat(f.particle_size / 2.0);
        let p = DVec3::from(*p);
        out = Some(match out {
            None => (p - r, p + r),
            Some((lo, hi)) => (lo.min(p - r), hi.max(p + r)),
        });
    }
    out.map(|(lo, hi)| (lo.to_array(), hi.to_array()))
}

impl RenderScene {
    /// The look of `world`'s scene.
    pub fn new(world: &World) -> RenderScene {
        let scene = &world.scene;
        let mut materials: Vec<Material> = scene
            .fluids
            .iter()
            .map(|f| Material {
                colour: f.colour.map(|c| c as f32),
                radius: (f.particle_size / 2.0) as f32,
            })
            .collect();
        // One body per object, in scene order.
        materials.extend(scene.objects.iter().map(|o| Material {
            colour: o.colour.map(|c| c as f32),
            radius: 0.0,
        }));
        RenderScene {
            name: scene.name.clone(),
            materials,
            fluid_names: scene.fluids.iter().map(|f| f.name.clone()).collect(),
            bodies: world
                .bodies
                .iter()
                .map(|b| BodyMesh {
                    name: b.body.name.clone(),
                    vertices: flat(&b.mesh),
                })
                .collect(),
            container: scene.environment.as_ref().map(|e| (e.min(), e.max())),
            reflective: scene.environment.as_ref().is_some_and(|e| e.reflective),
            initial_bounds: initial_bounds(world),
        }
    }

    /// The instance data of `rec`. Fluids and objects are matched by name; a fluid or
    /// object the scene does not have is an error naming it.
    pub fn frame(&self, rec: &FrameRecord) -> Result<FrameData, RenderError> {
        let mut out = FrameData {
            number: rec.number,
            ..Default::default()
        };
        let n: usize = rec.fluids.iter().map(|f| f.positions.len()).sum();
        out.positions.reserve(n);
        out.entities.reserve(n);
        for f in &rec.fluids {
            let e = self
                .fluid_names
                .iter()
                .position(|name| *name == f.name)
                .ok_or_else(|| RenderError::Frame {
                    frame: rec.number,
                    what: format!("fluid `{}` is not in scene `{}`", f.name, self.name),
                })?;
            for p in &f.positions {
                out.positions.push([p[0], p[1], p[2], 0.0]);
                out.entities.push(e as u32);
            }
        }
        // An object the frame does not mention collapses to a point (draws nothing).
        out.bodies = vec![Mat4::from_scale(glam::Vec3::ZERO); self.bodies.len()];
        for o in &rec.objects {
            let k = self
                .bodies
                .iter()
                .position(|b| b.name == o.name)
                .ok_or_else(|| RenderError::Frame {
                    frame: rec.number,
                    what: format!("object `{}` is not in scene `{}`", o.name, self.name),
                })?;
            let q = DQuat::from_xyzw(o.rotation[0], o.rotation[1], o.rotation[2], o.rotation[3])
                .normalize();
            out.bodies[k] = glam::DMat4::from_scale_rotation_translation(
                DVec3::splat(o.uniform_scale),
                q,
                DVec3::from(o.position),
            )
            .as_mat4();
        }
        Ok(out)
    }

    /// The box a default camera frames: the container, else the initial state's
    /// particles (a unit box around the origin when there are none). The same for every
    /// frame, so split frame ranges see the same camera.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match self.container.or(self.initial_bounds) {
            Some((lo, hi)) => (DVec3::from(lo), DVec3::from(hi)),
            None => (DVec3::splat(-1.0), DVec3::splat(1.0)),
        }
    }

    /// The floor rectangle (min x, min z, max x, max z), when there is a floor.
    pub fn floor_rect(&self) -> Option<[f32; 4]> {
        self.container
            .map(|(lo, hi)| [lo[0] as f32, lo[2] as f32, hi[0] as f32, hi[2] as f32])
    }
}
