//! The blobby surface (issue 10): spheres, components, the lattice block's volume with and
//! without volume control, closed / outward / non-degenerate meshes checked by a checker
//! written here (independent of the mesher), normals, and the `<Surface>` element's errors.

use softsub::scene::{SurfaceDesc, parse_scene_str};
use softsub::surface::marching_cubes::TriMesh;
use softsub::surface::{SurfaceError, SurfaceSettings, surface_points};
use std::collections::HashMap;
use std::path::Path;

use crate::common;

/// What the independent checker finds.
#[derive(Debug)]
struct Report {
    components: usize,
    /// Signed volume of each component (length³).
    volumes: Vec<f64>,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Panics unless `mesh` is closed (every edge in exactly two triangles, once each way, so
/// orientations agree), non-degenerate (three distinct vertices, area > 1e-12 × cell²),
/// every component encloses a positive volume (outward), and every vertex normal points
/// the way of its triangles' area-weighted normal.
fn check(mesh: &TriMesh, cell: f64) -> Report {
    assert!(!mesh.triangles.is_empty(), "empty mesh");
    assert_eq!(mesh.positions.len(), mesh.normals.len());
    let nv = mesh.positions.len();
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    let mut vertex_normal = vec![[0.0f64; 3]; nv];
    let mut used = vec![false; nv];
    for (k, t) in mesh.triangles.iter().enumerate() {
        assert!(
            t.iter().all(|&v| (v as usize) < nv),
            "triangle {k} indexes past the vertices"
        );
        assert!(
            t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
            "triangle {k} repeats a vertex: {t:?}"
        );
        let p = t.map(|v| mesh.positions[v as usize]);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let area = 0.5 * dot(n, n).sqrt();
        assert!(
            area > 1e-12 * cell * cell,
            "triangle {k} is degenerate (area {area:e})"
        );
        for i in 0..3 {
            let e = (t[i], t[(i + 1) % 3]);
            *directed.entry(e).or_insert(0) += 1;
            used[t[i] as usize] = true;
            for d in 0..3 {
                vertex_normal[t[i] as usize][d] += n[d];
            }
        }
    }
    for (&(a, b), &count) in &directed {
        assert_eq!(
            count, 1,
            "directed edge {a}->{b} used {count} times (not manifold / flipped)"
        );
        assert!(
            directed.contains_key(&(b, a)),
            "edge {a}-{b} has one triangle only (a hole)"
        );
    }
    assert!(used.iter().all(|&u| u), "unused vertex");
    for (v, face_normal) in vertex_normal.iter().enumerate().take(nv) {
        let n = mesh.normals[v].map(f64::from);
        assert!(
            (dot(n, n).sqrt() - 1.0).abs() < 1e-3,
            "normal {v} is not unit"
        );
        assert!(
            dot(n, *face_normal) > 0.0,
            "normal of vertex {v} points inward against its triangles"
        );
    }
    // Components by shared vertices.
    let mut parent: Vec<usize> = (0..nv).collect();
    for t in &mesh.triangles {
        let a = find(&mut parent, t[0] as usize);
        for &v in &t[1..] {
            let b = find(&mut parent, v as usize);
            parent[b] = a;
        }
    }
    let mut roots: HashMap<usize, usize> = HashMap::new();
    let mut volumes = Vec::new();
    for t in &mesh.triangles {
        let r = find(&mut parent, t[0] as usize);
        let next = roots.len();
        let id = *roots.entry(r).or_insert(next);
        if id == volumes.len() {
            volumes.push(0.0);
        }
        let p = t.map(|v| mesh.positions[v as usize]);
        volumes[id] += dot(p[0], cross(p[1], p[2])) / 6.0;
    }
    for (i, v) in volumes.iter().enumerate() {
        assert!(*v > 0.0, "component {i} has volume {v}: inward-oriented");
    }
    Report {
        components: volumes.len(),
        volumes,
    }
}

/// Default settings for particles of size `d` at lattice spacing `s`.
fn settings(d: f64, s: f64, volume_control: bool) -> SurfaceSettings {
    let mut fluid = common::fluid("f", vec![[0.0; 3]]);
    fluid.particle_size = d;
    fluid.surface = SurfaceDesc {
        lattice_spacing: Some(s),
        volume_control: Some(volume_control),
        ..SurfaceDesc::default()
    };
    SurfaceSettings::of(&fluid)
}

#[test]
fn lone_particle_is_a_sphere_of_half_the_particle_size() {
    for &d in &[1.0, 0.3] {
        let s = settings(d, d, true);
        let c = [0.37 * d, -1.2 * d, 5.0 * d];
        let out = surface_points(&[c], &s, None).unwrap();
        let rep = check(&out.mesh, s.cell_size);
        assert_eq!(rep.components, 1);
        let r = d / 2.0;
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        // The radius of the sphere of the mesh's volume: within 5 % (the flat triangles of
        // the default cell, 2 per radius, make the volume itself about 11 % low).
        let rel = out.volume / sphere - 1.0;
        let equivalent = (out.volume / (4.0 / 3.0 * std::f64::consts::PI)).cbrt();
        assert!(
            (equivalent / r - 1.0).abs() < 0.05,
            "d {d}: volume radius {equivalent} vs {r}"
        );
        assert!(
            rel.abs() < 0.13,
            "d {d}: volume {} vs sphere {sphere} ({rel:+.3})",
            out.volume
        );
        assert!((rep.volumes[0] - out.volume).abs() < 1e-9 * sphere);
        for p in &out.mesh.positions {
            let dist = dot(sub(*p, c), sub(*p, c)).sqrt();
            assert!(
                (dist / r - 1.0).abs() < 0.05,
                "vertex at {dist} from the centre, radius {r}"
            );
        }
        // Normals point away from the centre.
        for (p, n) in out.mesh.positions.iter().zip(&out.mesh.normals) {
            let radial = sub(*p, c);
            let n = n.map(f64::from);
            assert!(
                dot(n, radial) / dot(radial, radial).sqrt() > 0.95,
                "normal off radial"
            );
        }
    }
}

#[test]
fn two_particles_far_apart_are_two_closed_components() {
    let s = settings(1.0, 1.0, true);
    let out = surface_points(&[[0.0, 0.0, 0.0], [4.0, 0.5, 0.0]], &s, None).unwrap();
    let rep = check(&out.mesh, s.cell_size);
    assert_eq!(rep.components, 2);
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
    for v in &rep.volumes {
        assert!((v / sphere - 1.0).abs() < 0.13, "{v}");
    }
}

#[test]
fn two_particles_close_together_merge_into_one() {
    let s = settings(1.0, 1.0, true);
    let out = surface_points(&[[0.0, 0.0, 0.0], [0.9, 0.0, 0.0]], &s, None).unwrap();
    let rep = check(&out.mesh, s.cell_size);
    assert_eq!(rep.components, 1);
    // Still two components when they sit far enough apart that the fields do not join.
    let out = surface_points(&[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], &s, None).unwrap();
    assert_eq!(check(&out.mesh, s.cell_size).components, 2);
}

fn block(n: usize, s: f64) -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                pts.push([i as f64 * s + 0.1, j as f64 * s + 3.0, k as f64 * s - 2.0]);
            }
        }
    }
    pts
}

#[test]
fn lattice_block_keeps_its_volume_with_control_and_swells_without() {
    for &(n, s) in &[(8usize, 1.0f64), (6, 0.5)] {
        let pts = block(n, s);
        let target = (n * n * n) as f64 * s.powi(3);
        let on = surface_points(&pts, &settings(s, s, true), None).unwrap();
        let rep = check(&on.mesh, s / 4.0);
        assert_eq!(rep.components, 1);
        assert_eq!(on.target_volume, target);
        let rel_on = on.volume / target - 1.0;
        assert!(
            rel_on.abs() < 0.05,
            "{n}³ block, control on: {:.3} vs {target} ({rel_on:+.3})",
            on.volume
        );
        let off = surface_points(&pts, &settings(s, s, false), None).unwrap();
        check(&off.mesh, s / 4.0);
        let rel_off = off.volume / target - 1.0;
        assert!(rel_off > 0.15, "control off should swell: {rel_off:+.3}");
        assert!(off.volume > on.volume * 1.1);
    }
}

#[test]
fn walls_clip_and_close_the_surface() {
    // A block resting on the floor and against a side wall: the mesh stays closed, nothing
    // goes below the floor or past the wall, and the floor face is flat on y = 0.
    let mut pts = Vec::new();
    for k in 0..5 {
        for j in 0..5 {
            for i in 0..5 {
                pts.push([-4.7 + i as f64, 0.3 + j as f64, k as f64]);
            }
        }
    }
    let walls = Some(([-5.0, 0.0, -5.0], [5.0, 10.0, 5.0]));
    let s = settings(1.0, 1.0, true);
    let out = surface_points(&pts, &s, walls).unwrap();
    let rep = check(&out.mesh, s.cell_size);
    assert_eq!(rep.components, 1);
    for p in &out.mesh.positions {
        assert!(
            p[1] >= -1e-9 && p[0] >= -5.0 - 1e-9 && p[0] <= 5.0,
            "{p:?} outside the container"
        );
    }
    // The wall's plane runs through grid nodes: its vertices sit 1e-3 of a cell inside.
    let on_floor = out
        .mesh
        .positions
        .iter()
        .filter(|p| p[1].abs() < 2e-3 * s.cell_size)
        .count();
    assert!(on_floor > 50, "{on_floor} vertices on the floor");
    // The particles' cells reach 0.2 past the floor and the wall: those slices are cut.
    let rel = out.volume / (4.8 * 4.8 * 5.0) - 1.0;
    assert!(rel.abs() < 0.05, "{rel:+.3}");
}

#[test]
fn surfaces_do_not_depend_on_the_thread_count() {
    let pts: Vec<[f64; 3]> = block(7, 1.0)
        .into_iter()
        .enumerate()
        .map(|(i, p)| [p[0] + 0.13 * ((i * 7919) % 11) as f64 / 11.0, p[1], p[2]])
        .collect();
    let s = settings(1.0, 1.0, true);
    let a = surface_points(&pts, &s, None).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| surface_points(&pts, &s, None).unwrap());
    assert_eq!(a, b);
    check(&a.mesh, s.cell_size);
}

const SCENE_HEAD: &str = r#"<Scene Name="t">
  <Fluid Name="honey" ParticleSize="1">
"#;

fn parse(surface_line: &str) -> Result<softsub::scene::SceneDesc, softsub::scene::SceneError> {
    let text = format!(
        "{SCENE_HEAD}    {surface_line}\n    <Box Min=\"0 0 0\" Max=\"2 2 2\" Spacing=\"1\"/>\n  </Fluid>\n</Scene>\n"
    );
    parse_scene_str(&text, Path::new("t.scene"))
}

#[test]
fn surface_element_defaults_and_values() {
    let scene = parse("").unwrap();
    let s = SurfaceSettings::of(&scene.fluids[0]);
    assert_eq!(
        (s.radius, s.threshold, s.cell_size, s.volume_control),
        (1.5, 0.75, 0.25, true)
    );
    assert_eq!(s.spacing, 1.0);
    assert_eq!(scene.fluids[0].positions.len(), 27);
    let scene =
        parse(r#"<Surface Radius="2" Threshold="0.5" CellSize="0.1" VolumeControl="false"/>"#)
            .unwrap();
    let s = SurfaceSettings::of(&scene.fluids[0]);
    assert_eq!(
        (s.radius, s.threshold, s.cell_size, s.volume_control),
        (2.0, 0.5, 0.1, false)
    );
}

#[test]
fn bad_surface_attributes_are_located_errors() {
    for (attr, needle) in [
        (r#"Radius="-1""#, "> 0"),
        (r#"CellSize="0""#, "> 0"),
        (r#"Threshold="0""#, "(0, 1)"),
        (r#"Threshold="1""#, "(0, 1)"),
        (r#"Threshold="1.5""#, "[0, 1]"),
        (r#"VolumeControl="maybe""#, "true, false"),
        (r#"Raduis="1""#, "unknown attribute"),
    ] {
        let err = parse(&format!("<Surface {attr}/>")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(needle), "{attr}: {msg}");
        assert_eq!(err.line(), Some(3), "{attr}: {msg}");
        let col = err.column().unwrap_or(0);
        assert!(
            col > 10,
            "{attr}: column {col} should point at the attribute: {msg}"
        );
        assert!(msg.contains("t.scene:3:"), "{msg}");
    }
    let err = parse("<Surface/><Surface/>").unwrap_err();
    assert_eq!(err.line(), Some(3), "{err}");
}

#[test]
fn a_cell_size_beyond_the_memory_is_refused_naming_the_figure() {
    let mut s = settings(1.0, 1.0, true);
    s.cell_size = 1e-5;
    let err = surface_points(&block(3, 1.0), &s, None).unwrap_err();
    assert!(matches!(err, SurfaceError::Memory { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("would need about") && msg.contains("available"),
        "{msg}"
    );
    assert!(msg.contains("1e-5") || msg.contains("0.00001"), "{msg}");
}

const SMALL: &str = r#"<Scene Name="blob" FramesPerSecond="24" Frames="4" Substeps="8">
  <Environment Width="20" Height="20" Depth="20"/>
  <Fluid Name="dough" ParticleSize="1">
    <Box Min="-2 0.5 -2" Max="2 4.5 2" Spacing="1"/>
  </Fluid>
</Scene>
"#;

fn softsub(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(args)
        .output()
        .expect("run softsub")
}

#[test]
fn recorded_surfaces_equal_the_run_s_and_a_split_range_equals_the_whole() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("blob.scene");
    std::fs::write(&scene, SMALL).unwrap();
    let scene_s = scene.to_str().unwrap();
    let run = softsub(&[
        "-q",
        "run",
        scene_s,
        "--format",
        "sim,surface",
        "--backend",
        "cpu",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let during = dir.path().join("blobSim").join("surface");
    let whole = dir.path().join("whole");
    let split = dir.path().join("split");
    let out = softsub(&["-q", "surface", scene_s, "--out", whole.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.contains("5 frames") && line.contains("triangles") && line.contains("of N × s³"),
        "{line}"
    );
    for range in ["0..2", "3..4"] {
        let out = softsub(&[
            "-q",
            "surface",
            scene_s,
            "--frames",
            range,
            "--out",
            split.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for f in 0..=4 {
        let name = format!("dough.{f:04}.obj");
        let a = std::fs::read(during.join(&name)).unwrap();
        let b = std::fs::read(whole.join("surface").join(&name)).unwrap();
        let c = std::fs::read(split.join("surface").join(&name)).unwrap();
        assert!(a == b, "frame {f}: recorded surface differs from the run's");
        assert!(b == c, "frame {f}: split range differs from the whole");
        assert!(a.starts_with(b"# softsub surface"));
    }
    // No temporary files left behind.
    for d in [&during, &whole.join("surface")] {
        for e in std::fs::read_dir(d).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(n.ends_with(".obj") && !n.starts_with('.'), "{n}");
        }
    }
    // A cell size the machine cannot hold is refused before anything is written.
    let refused = dir.path().join("refused");
    let out = softsub(&[
        "-q",
        "surface",
        scene_s,
        "--cell-size",
        "0.00001",
        "--out",
        refused.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("would need about"), "{err}");
    assert!(!refused.join("surface").exists());
}

/// Triangles, vertices, enclosed volume (length³) and area (length²) of a mesh, summed
/// over its triangles in an order of their positions (each triangle turned to start at
/// its least corner, keeping its winding), so that the figures depend on the geometry
/// only, not on how the vertices are numbered.
fn figures(mesh: &TriMesh) -> (usize, usize, f64, f64) {
    let mut tris: Vec<[[f64; 3]; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let c = t.map(|v| mesh.positions[v as usize]);
            let first = (0..3)
                .min_by(|&a, &b| c[a].partial_cmp(&c[b]).unwrap())
                .unwrap();
            [c[first], c[(first + 1) % 3], c[(first + 2) % 3]]
        })
        .collect();
    tris.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let (mut volume, mut area) = (0.0, 0.0);
    for p in &tris {
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        area += 0.5 * dot(n, n).sqrt();
        volume += dot(p[0], cross(p[1], p[2])) / 6.0;
    }
    (mesh.triangles.len(), mesh.positions.len(), volume, area)
}

/// The clouds of [`the_mesh_is_the_one_of_the_mesher_before_issue_25`]: a jittered block
/// across several tiles, clipped by a floor and a side wall, a lone particle and a pair.
fn golden_cloud() -> Vec<[f64; 3]> {
    let mut pts = common::lattice([-7.0, 0.3, -7.0], [14, 9, 14], 1.0, 0.15, 25);
    pts.push([20.0, 5.0, 3.0]);
    pts.push([30.0, 5.0, 3.0]);
    pts.push([30.9, 5.3, 3.1]);
    pts
}

/// The reference mesher of issue 25 (tiles, scattered node values, trimmed particle
/// lists; [`softsub::surface::surface_points_reference`], every node's exact value)
/// makes the very mesh of the one before it (blocks, gathered node values): the same
/// node sums in the same order, the same vertex placement. The figures are that older
/// mesher's (commit 8459484, `figures` of its meshes): any change to the vertices'
/// positions or to the triangulation beyond rounding moves the area or the volume. The
/// narrow band's mesh is checked against this reference's in
/// [`the_narrow_band_keeps_the_reference_surface`].
#[test]
fn the_mesh_is_the_one_of_the_mesher_before_issue_25() {
    let pts = golden_cloud();
    let walls = Some(([-6.5, 0.0, -50.0], [50.0, 50.0, 50.0]));
    let golden = [
        (
            0.25,
            true,
            (30608, 15310, 1590.9458737076168, 825.3385586049469),
        ),
        (
            0.2,
            false,
            (49004, 24508, 1738.449627266973, 872.3401060454836),
        ),
    ];
    for (cell, control, want) in golden {
        let mut s = settings(1.0, 1.0, control);
        s.cell_size = cell;
        let out = softsub::surface::surface_points_reference(&pts, &s, walls).unwrap();
        let rep = check(&out.mesh, cell);
        assert_eq!(rep.components, 3, "block, lone particle, pair");
        let got = figures(&out.mesh);
        assert_eq!((got.0, got.1), (want.0, want.1), "cell {cell}: counts");
        for (what, g, w) in [("volume", got.2, want.2), ("area", got.3, want.3)] {
            assert!(
                (g / w - 1.0).abs() < 1e-12,
                "cell {cell}: {what} {g} vs the older mesher's {w}"
            );
        }
    }
}

/// The closest distance (length) from `p` to the triangle `a b c` (Ericson's
/// closest-point regions).
fn point_triangle_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    let at = |q: [f64; 3]| {
        let d = sub(p, q);
        dot(d, d).sqrt()
    };
    let lerp = |u: [f64; 3], v: [f64; 3], t: f64| {
        [
            u[0] + t * (v[0] - u[0]),
            u[1] + t * (v[1] - u[1]),
            u[2] + t * (v[2] - u[2]),
        ]
    };
    if d1 <= 0.0 && d2 <= 0.0 {
        return at(a);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return at(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return at(lerp(a, b, d1 / (d1 - d3)));
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return at(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return at(lerp(a, c, d2 / (d2 - d6)));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return at(lerp(b, c, (d4 - d3) / ((d4 - d3) + (d5 - d6))));
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    at([
        a[0] + ab[0] * v + ac[0] * w,
        a[1] + ab[1] * v + ac[1] * w,
        a[2] + ab[2] * v + ac[2] * w,
    ])
}

/// Mean and max distance (length) from the vertices of `from` above `y > floor` to the
/// surface `to`, searched within `reach` (a vertex with no triangle of `to` that near
/// counts as `reach` away).
fn surface_distance(from: &TriMesh, to: &TriMesh, floor: f64, reach: f64) -> (f64, f64) {
    let key = |p: [f64; 3]| p.map(|v| (v / reach).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, t) in to.triangles.iter().enumerate() {
        let p = t.map(|v| to.positions[v as usize]);
        let lo = key([0, 1, 2].map(|k| p[0][k].min(p[1][k]).min(p[2][k])));
        let hi = key([0, 1, 2].map(|k| p[0][k].max(p[1][k]).max(p[2][k])));
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    grid.entry([x, y, z]).or_default().push(i as u32);
                }
            }
        }
    }
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for &p in from.positions.iter().filter(|p| p[1] > floor) {
        let c = key(p);
        let mut best = reach;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    for &t in grid
                        .get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                        .into_iter()
                        .flatten()
                    {
                        let q = to.triangles[t as usize].map(|v| to.positions[v as usize]);
                        best = best.min(point_triangle_distance(p, q[0], q[1], q[2]));
                    }
                }
            }
        }
        sum += best;
        max = max.max(best);
        n += 1;
    }
    (sum / n.max(1) as f64, max)
}

/// The narrow band (issue 25) against the reference mesher
/// ([`softsub::surface::surface_points_reference`]: every node's exact value, the
/// mesher before the band, whose meshes the golden figures above pin) on a cloud big
/// enough to matter: a 40 × 14 × 40 jittered block on the floor and against a side
/// wall, a ball of particles, a lone one and a pair (22,6xx particles). Both meshes are
/// closed and manifold with the same components, the same volume within 0.5 %, and each
/// lies within 0.05 of the other, mean and max, above the floor.
#[test]
fn the_narrow_band_keeps_the_reference_surface() {
    // No cavity: `check` takes an inside-out component (a bubble) for a flipped one.
    let mut pts = common::lattice([-19.7, 0.3, -10.0], [40, 14, 40], 1.0, 0.15, 31);
    for k in 0..8 {
        for j in 0..8 {
            for i in 0..8 {
                let q = [i as f64 - 3.5, j as f64 - 3.5, k as f64 - 3.5];
                if dot(q, q) < 12.0 {
                    pts.push([40.0 + q[0], 10.0 + q[1], q[2]]);
                }
            }
        }
    }
    pts.extend([[60.0, 5.0, 3.0], [70.0, 5.0, 3.0], [70.9, 5.3, 3.1]]);
    let walls = Some(([-20.0, 0.0, -50.0], [100.0, 50.0, 50.0]));
    let s = settings(1.0, 1.0, true);
    let fast = surface_points(&pts, &s, walls).unwrap();
    let reference = softsub::surface::surface_points_reference(&pts, &s, walls).unwrap();
    let (rf, rr) = (
        check(&fast.mesh, s.cell_size),
        check(&reference.mesh, s.cell_size),
    );
    assert_eq!(rr.components, 4, "block, ball, lone particle, pair");
    assert_eq!(rf.components, rr.components, "components");
    let dv = fast.volume / reference.volume - 1.0;
    assert!(
        dv.abs() < 0.005,
        "volume {} vs the reference's {} ({dv:+.2e})",
        fast.volume,
        reference.volume
    );
    let floor = 1e-2 * s.cell_size;
    for (what, a, b) in [
        ("fast to reference", &fast, &reference),
        ("reference to fast", &reference, &fast),
    ] {
        let (mean, max) = surface_distance(&a.mesh, &b.mesh, floor, 4.0 * s.cell_size);
        eprintln!("{what}: mean {mean:.2e}, max {max:.2e}, volume {dv:+.2e}");
        assert!(mean < 0.05 && max < 0.05, "{what}: mean {mean}, max {max}");
    }
}
