//! Scene builders shared by the integration tests.
#![allow(dead_code)]

pub mod readers;

use softsub::scene::generate::SplitMix64;
use softsub::scene::*;

/// The spec's own example, with the elided `oil` fluid and `post` object filled in.
pub const SPEC_EXAMPLE: &str = r#"<Scene Name="honey" FramesPerSecond="24" Frames="120" Substeps="8">
  <Camera Eye="0 12 40" VerticalAngle="-10" HorizontalAngle="0"/>
  <Environment Width="40" Height="40" Depth="40" Reflective="true"
               NormalAttenuation="0.5" TangentAttenuation="0.9" Gravity="0 -9.81 0"/>
  <Interactions>
    <FluidFluid Function="Linear" Distance="1.0" Intercept="10" Slope="-10"
                MinimumForce="0" MaximumForce="5"/>
    <FluidObject Function="Linear" Distance="1.5" Intercept="7.5" Slope="-5"
                 MinimumForce="0" MaximumForce="5"/>
    <Pair A="honey" B="oil" Function="LennardJones" Distance="1.2" Amplitude="0.5"
          FiniteDistance="0.9" MinimumForce="-1" MaximumForce="5" Damping="0.1"/>
  </Interactions>
  <Fluid Name="honey" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.5" InitialSpeed="0 0 0"
         ParticleSize="1" Colour="1 0.7 0.1" NumberOfParticles="3">
    <Particles>0 5 0  1 5 0  0 6 0</Particles>
  </Fluid>
  <Fluid Name="oil" InteractionDistance="1.4" Amplitude="1" FiniteDistance="0.9"
         MinimumForce="-1" MaximumForce="10" Viscosity="0.1" InitialSpeed="0 0 0"
         ParticleSize="0.9" Colour="0.9 0.8 0.2">
    <Box Min="-5 10 -5" Max="5 20 5" Spacing="1" Jitter="0.05" Seed="7"/>
  </Fluid>
  <Object Name="ball" Shape="Sphere" Radius="2" ParticleSize="0.5" UniformScale="1"
          InitialPosition="0 15 0" InitialRotation="0 0 0"
          InitialLinearVelocity="0 0 0" InitialAngularVelocity="0 0 0"
          NormalAttenuation="0.6" TangentAttenuation="0.8" Mass="10" IsDynamic="true"/>
  <Object Name="post" Filename="postGeo/post.obj" ParticleSize="0.5" UniformScale="1"
          InitialPosition="0 0 0" InitialRotation="0 45 0"
          InitialLinearVelocity="0 0 0" InitialAngularVelocity="0 0 0"
          NormalAttenuation="0.5" TangentAttenuation="0.9" Mass="100" IsDynamic="false"/>
</Scene>
"#;

/// [`SPEC_EXAMPLE`] without its `Object` elements (the `post` names a mesh file the
/// scene's folder does not have): the fluids and interactions a run can start from.
pub fn spec_example_without_objects() -> String {
    let start = SPEC_EXAMPLE
        .find("  <Object ")
        .expect("the example has objects");
    let end = SPEC_EXAMPLE.find("</Scene>").expect("the example ends");
    format!("{}{}", &SPEC_EXAMPLE[..start], &SPEC_EXAMPLE[end..])
}

/// A fluid with the spec's example parameters at the given positions.
pub fn fluid(name: &str, positions: Vec<[f64; 3]>) -> FluidDesc {
    FluidDesc {
        name: name.into(),
        function: ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude: 2.0,
                finite_distance: 1.0,
            },
            distance: 1.6,
            minimum_force: -2.0,
            maximum_force: 20.0,
        },
        viscosity: 0.5,
        initial_speed: [0.0; 3],
        particle_size: 1.0,
        colour: [1.0; 3],
        particle_mass: 1.0,
        positions,
        surface: Default::default(),
        pour: Default::default(),
    }
}

/// A scene with no container, the given gravity and fluids.
pub fn scene(gravity: [f64; 3], fluids: Vec<FluidDesc>) -> SceneDesc {
    SceneDesc {
        name: "test".into(),
        frames_per_second: 24.0,
        frames: 24,
        substeps: 8,
        camera: None,
        environment: None,
        gravity,
        interactions: InteractionsDesc::default(),
        fluids,
        objects: Vec::new(),
        sinks: Vec::new(),
        fields: Vec::new(),
    }
}

/// A container of the given size.
pub fn container(width: f64, height: f64, depth: f64) -> EnvironmentDesc {
    EnvironmentDesc {
        width,
        height,
        depth,
        reflective: true,
        normal_attenuation: 0.5,
        tangent_attenuation: 0.9,
    }
}

/// A jittered cubic lattice of `nx × ny × nz` points at `spacing`, from `origin`.
pub fn lattice(
    origin: [f64; 3],
    n: [usize; 3],
    spacing: f64,
    jitter: f64,
    seed: u64,
) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(
        seed.wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407),
    );
    let mut out = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let mut p = [
                    origin[0] + i as f64 * spacing,
                    origin[1] + j as f64 * spacing,
                    origin[2] + k as f64 * spacing,
                ];
                for c in p.iter_mut() {
                    *c += (rng.next_f64() * 2.0 - 1.0) * jitter * spacing;
                }
                out.push(p);
            }
        }
    }
    out
}

/// The generator's own SplitMix64 (`softsub::scene::generate`), for reproducible test
/// clouds: `Rng(seed).next()` is uniform in [0, 1).
pub struct Rng(pub u64);
impl Rng {
    /// Uniform in [0, 1): [`SplitMix64::next_f64`] on this state.
    pub fn next(&mut self) -> f64 {
        let mut g = SplitMix64::new(self.0);
        let x = g.next_f64();
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        x
    }
}

/// A GPU context for a GPU test, or `None` with a message when there is no adapter;
/// with `CI` set a missing adapter is a failure (CI installs lavapipe and must never
/// skip the GPU tests).
pub fn gpu_or_skip(what: &str) -> Option<softsub::backend::gpu::context::GpuContext> {
    match softsub::backend::gpu::context::GpuContext::new(false) {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            skip_unless_ci(what, format!("no GPU adapter is usable ({e})"));
            None
        }
    }
}

/// The one skip rule for tests that need something optional (a GPU adapter, a display,
/// a Python package): outside CI print why `what` is skipped; with `CI` set, fail.
pub fn skip_unless_ci(what: &str, why: impl std::fmt::Display) {
    if std::env::var_os("CI").is_some() {
        panic!("CI is set, so {what} must not be skipped: {why}");
    }
    eprintln!("skipping {what}: {why}");
}

/// The first Python of `$env_var`, then `venv_python`, that imports `imports` (a Python
/// `import` list), or `None` after a skip message naming every candidate tried and why
/// (`skip_unless_ci`: in CI that is a failure). `wants` says what the Python must have.
pub fn find_python(
    env_var: &str,
    venv_python: &str,
    imports: &str,
    wants: &str,
    test: &str,
) -> Option<std::path::PathBuf> {
    use std::path::PathBuf;
    let mut tried = Vec::new();
    let candidates: Vec<PathBuf> = std::env::var_os(env_var)
        .map(PathBuf::from)
        .into_iter()
        .chain([PathBuf::from(venv_python)])
        .collect();
    for py in candidates {
        match std::process::Command::new(&py)
            .args(["-c", &format!("import {imports}")])
            .output()
        {
            Ok(o) if o.status.success() => return Some(py),
            Ok(o) => tried.push(format!(
                "{}: {}",
                py.display(),
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            )),
            Err(e) => tried.push(format!("{}: {e}", py.display())),
        }
    }
    let why = format!(
        "no Python with {wants} (set {env_var} or run .ci/run): {}",
        tried.join("; ")
    );
    skip_unless_ci(test, why);
    None
}

/// Asserts that the run `o` ended by `kill -9` (`SIGKILL`), printing its stderr if not.
pub fn assert_killed(o: &std::process::Output) {
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        o.status.signal(),
        Some(libc::SIGKILL),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every file under `dir` (relative path → bytes), the run's lock file left out.
pub fn tree(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    use std::collections::BTreeMap;
    use std::path::Path;
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else if p.file_name().is_some_and(|n| n != "softsub.lock") {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The same files under `a` and `b` (the lock left out), byte for byte: the first file
/// that differs, or the lists of names, in the failure.
pub fn assert_same_tree(a: &std::path::Path, b: &std::path::Path) {
    let (ta, tb) = (tree(a), tree(b));
    let ka: Vec<_> = ta.keys().collect();
    let kb: Vec<_> = tb.keys().collect();
    assert_eq!(
        ka,
        kb,
        "different files under {} and {}",
        a.display(),
        b.display()
    );
    for (k, v) in &ta {
        assert!(
            v == &tb[k],
            "{k} differs under {} and {}",
            a.display(),
            b.display()
        );
    }
}
