//! The Rust side of every GPU kernel against its WGSL, as naga (the WGSL compiler wgpu
//! uses, same version) parses it. Needs no GPU: it runs everywhere.
//!
//! - every `#[repr(C)]` struct shared with WGSL has the size and member offsets (and
//!   member names) naga computes for its WGSL twin, and every WGSL struct has a twin;
//! - every kernel's binding table ([`softsub::backend::gpu::kernel::Shader`]) names
//!   its shader's `@binding` variables in order, with the right address space and
//!   access;
//! - every entry point runs `layout::WORKGROUP_SIZE` threads, and no shader spells a
//!   workgroup size as a literal;
//! - each kernel's WGSL file is named like the Rust file owning it
//!   (`src/backend/gpu/kernels/x.rs` owns `shaders/x.wgsl`), and every file in
//!   `shaders/` is a kernel's, the shared prelude `common.wgsl`, a shared piece
//!   (`kernel::ALL_PIECES`; both variants of a kernel with held bindings parse), or a render pipeline's
//!   (`src/render/X.rs` owns `shaders/render_X.wgsl`; `render_common.wgsl` is the render
//!   prelude, whose `Globals` is checked against `render::common::Globals`).

use softsub::backend::gpu::kernel::{BindingKind, Shader};
use softsub::backend::gpu::kernels::ALL_SHADERS;
use softsub::backend::gpu::kernels::bodies::{BodyRange, BodyTransform};
use softsub::backend::gpu::kernels::fields::GpuField;
use softsub::backend::gpu::layout::{
    ListParams, PourCandidate, PourParams, PourRegion, ScanParams, SimParams, WORKGROUP_SIZE,
};
use softsub::model::forces::{PairRule, TableRef};
use softsub::render::common::Globals;
use std::collections::BTreeSet;
use std::mem::{offset_of, size_of};
use std::path::Path;

/// A Rust struct's layout: its WGSL name, size and `(member, offset)` in order.
struct RustLayout {
    wgsl_name: &'static str,
    size: usize,
    fields: Vec<(&'static str, usize)>,
}

macro_rules! rust_layout {
    ($t:ty, [$($f:ident),* $(,)?]) => {
        RustLayout {
            wgsl_name: stringify!($t),
            size: size_of::<$t>(),
            fields: vec![$((stringify!($f), offset_of!($t, $f))),*],
        }
    };
}

/// Every Rust struct mirrored in WGSL, with all its fields.
fn rust_layouts() -> Vec<RustLayout> {
    vec![
        rust_layout!(
            SimParams,
            [
                n,
                entity_count,
                bucket_count,
                mask_x,
                mask_y,
                mask_z,
                shift_y,
                shift_z,
                cell_size,
                inv_cell,
                dt,
                max_cutoff2,
                gravity,
                wall_min,
                wall_max,
                normal_attenuation,
                tangent_attenuation,
                _pad0,
                _pad1,
            ]
        ),
        rust_layout!(ScanParams, [n, _pad0, _pad1, _pad2]),
        rust_layout!(TableRef, [offset, len, inv_dr, cutoff]),
        rust_layout!(PairRule, [function, viscosity, damping, cutoff2, table]),
        rust_layout!(BodyTransform, [r0, r1, r2, com, v, w]),
        rust_layout!(BodyRange, [first, count, _pad0, _pad1]),
        rust_layout!(ListParams, [n, slots, rebuild2, radius2]),
        rust_layout!(PourParams, [len, list, regions, _pad0]),
        rust_layout!(PourRegion, [a, b, kind, sinks, _pad0, _pad1]),
        rust_layout!(PourCandidate, [pos, index, ent, id, _pad0]),
        rust_layout!(
            GpuField,
            [
                position,
                direction,
                volume_size,
                kind,
                volume,
                has_max,
                refresh,
                magnitude,
                falloff,
                max_distance,
                a,
                b,
                slot,
                substeps,
                held_groups,
            ]
        ),
    ]
}

/// The render pipelines' shaders (`src/render/X.rs` owns `shaders/render_X.wgsl`; every
/// one is compiled after the render prelude `render_common.wgsl`, owned by
/// `src/render/common.rs`) and the Rust structs they share.
const RENDER_SHADERS: [&str; 4] = ["particles", "floor", "lines", "meshes"];

fn render_source(name: &str) -> (String, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let common = std::fs::read_to_string(root.join("shaders/render_common.wgsl")).unwrap();
    let own = std::fs::read_to_string(root.join(format!("shaders/render_{name}.wgsl"))).unwrap();
    (format!("render_{name}.wgsl"), format!("{common}\n{own}"))
}

#[test]
fn render_structs_have_the_layout_naga_gives_their_wgsl_twins() {
    let globals = rust_layout!(Globals, [view_proj, eye, light, floor_rect, params]);
    for name in RENDER_SHADERS {
        let (file, text) = render_source(name);
        let module = naga::front::wgsl::parse_str(&text)
            .unwrap_or_else(|e| panic!("{file}: {}", e.emit_to_string(&text)));
        let structs = wgsl_structs(&module);
        let (_, span, members) = structs
            .iter()
            .find(|(n, _, _)| n == "Globals")
            .unwrap_or_else(|| panic!("{file}: no Globals"));
        assert_eq!(*span as usize, globals.size, "{file}: Globals size");
        let wgsl: Vec<(&str, usize)> = members
            .iter()
            .map(|(n, o)| (n.as_str(), *o as usize))
            .collect();
        assert_eq!(
            wgsl, globals.fields,
            "{file}: Globals members (name, offset)"
        );
    }
}

/// `#[repr(C)]` structs of `src/` that are not uploaded (no WGSL twin), with why.
const NOT_SHARED: [(&str, &str); 1] = [(
    "GridParams",
    "the grid's fields travel inside SimParams; GridParams itself is never uploaded",
)];

fn parse(shader: &Shader) -> naga::Module {
    parse_for(shader, true)
}

/// The shader's variant: `held`, with its held bindings (`kernel::held`).
fn parse_for(shader: &Shader, held: bool) -> naga::Module {
    let text = shader.full_source_for(held);
    naga::front::wgsl::parse_str(&text).unwrap_or_else(|e| {
        panic!(
            "{}.wgsl (held {held}): {}",
            shader.name,
            e.emit_to_string(&text)
        )
    })
}

/// A WGSL struct as naga lays it out: `(name, size, [(member name, offset)])`.
type WgslStruct = (String, u32, Vec<(String, u32)>);

/// Every named struct of `module`.
fn wgsl_structs(module: &naga::Module) -> Vec<WgslStruct> {
    module
        .types
        .iter()
        .filter_map(|(_, t)| match (&t.name, &t.inner) {
            (Some(name), naga::TypeInner::Struct { members, span }) => Some((
                name.clone(),
                *span,
                members
                    .iter()
                    .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                    .collect(),
            )),
            _ => None,
        })
        .collect()
}

#[test]
fn shared_structs_have_the_layout_naga_gives_their_wgsl_twins() {
    let rust = rust_layouts();
    let mut seen = BTreeSet::new();
    for shader in ALL_SHADERS {
        let module = parse(shader);
        for (name, span, members) in wgsl_structs(&module) {
            let Some(r) = rust.iter().find(|r| r.wgsl_name == name) else {
                panic!(
                    "{}.wgsl: struct `{name}` has no Rust twin in this test",
                    shader.name
                );
            };
            assert_eq!(
                span as usize, r.size,
                "{}.wgsl: `{name}` is {span} bytes in WGSL, {} in Rust",
                shader.name, r.size
            );
            let wgsl: Vec<(&str, usize)> = members
                .iter()
                .map(|(n, o)| (n.as_str(), *o as usize))
                .collect();
            assert_eq!(
                wgsl, r.fields,
                "{}.wgsl: `{name}`'s members (name, offset) differ from Rust's",
                shader.name
            );
            seen.insert(name);
        }
    }
    for r in &rust {
        assert!(
            seen.contains(r.wgsl_name),
            "no shader declares `{}`",
            r.wgsl_name
        );
    }
}

/// Every `#[repr(C)]` struct in `src/` is in the table above or in [`NOT_SHARED`].
#[test]
fn every_repr_c_struct_is_checked() {
    let rust: BTreeSet<&str> = rust_layouts().iter().map(|r| r.wgsl_name).collect();
    let mut found = Vec::new();
    let mut stack = vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("src")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let text = std::fs::read_to_string(&p).unwrap();
            let lines: Vec<&str> = text.lines().collect();
            for (k, l) in lines.iter().enumerate() {
                if l.trim() != "#[repr(C)]" {
                    continue;
                }
                let decl = lines[k + 1..]
                    .iter()
                    .find(|l| l.contains("struct "))
                    .unwrap_or_else(|| panic!("{}: #[repr(C)] without a struct", p.display()));
                let name = decl
                    .split("struct ")
                    .nth(1)
                    .and_then(|s| s.split(|c: char| !c.is_alphanumeric() && c != '_').next())
                    .unwrap_or_default()
                    .to_string();
                found.push((name, p.display().to_string()));
            }
        }
    }
    assert!(found.len() >= rust.len(), "found only {found:?}");
    for (name, file) in found {
        assert!(
            rust.contains(name.as_str())
                || name == "Globals" // render_structs_have_the_layout_naga_gives_their_wgsl_twins
                || NOT_SHARED.iter().any(|(n, _)| *n == name),
            "{file}: #[repr(C)] struct `{name}` is neither checked against WGSL here nor listed as not shared"
        );
    }
}

#[test]
fn binding_tables_match_the_shaders() {
    for (shader, held) in ALL_SHADERS.iter().flat_map(|s| [(*s, true), (*s, false)]) {
        let want_bindings: Vec<_> = shader.bindings_for(held).collect();
        // The held bindings come last (the other variant's numbers are the same).
        let first_held = shader.bindings.iter().position(|b| b.held);
        assert!(
            first_held.is_none_or(|k| shader.bindings[k..].iter().all(|b| b.held)),
            "{}: held bindings not last",
            shader.name
        );
        let module = parse_for(shader, held);
        let mut globals: Vec<(u32, String, naga::AddressSpace)> = module
            .global_variables
            .iter()
            .filter_map(|(_, g)| {
                let b = g.binding.as_ref()?;
                assert_eq!(b.group, 0, "{}.wgsl: bind group {}", shader.name, b.group);
                Some((b.binding, g.name.clone().unwrap_or_default(), g.space))
            })
            .collect();
        globals.sort_by_key(|g| g.0);
        assert_eq!(
            globals.len(),
            want_bindings.len(),
            "{}.wgsl (held {held}) binds {} buffers, its table {}",
            shader.name,
            globals.len(),
            want_bindings.len()
        );
        for (k, ((binding, name, space), want)) in globals.iter().zip(want_bindings).enumerate() {
            assert_eq!(
                *binding as usize, k,
                "{}.wgsl: bindings not 0, 1, …",
                shader.name
            );
            assert_eq!(name, want.name, "{}.wgsl @binding({k})", shader.name);
            let kind = match space {
                naga::AddressSpace::Uniform => BindingKind::Uniform,
                naga::AddressSpace::Storage { access } => BindingKind::Storage {
                    read_only: !access.contains(naga::StorageAccess::STORE),
                },
                other => panic!("{}.wgsl `{name}`: address space {other:?}", shader.name),
            };
            assert_eq!(kind, want.kind, "{}.wgsl `{name}`", shader.name);
        }
    }
}

#[test]
fn entry_points_run_the_rust_workgroup_size() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for shader in ALL_SHADERS {
        let module = parse(shader);
        let names: Vec<&str> = module
            .entry_points
            .iter()
            .map(|e| e.name.as_str())
            .collect();
        assert_eq!(names, shader.entry_points, "{}.wgsl", shader.name);
        for e in &module.entry_points {
            assert_eq!(
                e.workgroup_size,
                [WORKGROUP_SIZE, 1, 1],
                "{}.wgsl `{}`",
                shader.name,
                e.name
            );
        }
    }
    for f in std::fs::read_dir(root.join("shaders")).unwrap() {
        let p = f.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        for (k, l) in text.lines().enumerate() {
            if let Some(rest) = l.split("@workgroup_size(").nth(1) {
                assert!(
                    !rest.starts_with(|c: char| c.is_ascii_digit()),
                    "{}:{}: a literal workgroup size; use WORKGROUP_SIZE",
                    p.display(),
                    k + 1
                );
            }
        }
    }
}

#[test]
fn each_wgsl_file_is_named_like_the_rust_file_owning_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut owned = BTreeSet::from(["common.wgsl".to_string()]);
    let common = std::fs::read_to_string(root.join("shaders/common.wgsl")).unwrap();
    assert_eq!(common, softsub::backend::gpu::kernel::COMMON_SOURCE);
    assert!(
        common.starts_with("// The shared prelude"),
        "common.wgsl's header must say it is the shared prelude"
    );
    for shader in ALL_SHADERS {
        let wgsl = root.join(format!("shaders/{}.wgsl", shader.name));
        let rs = root.join(format!("src/backend/gpu/kernels/{}.rs", shader.name));
        assert_eq!(
            std::fs::read_to_string(&wgsl).unwrap(),
            shader.source,
            "{} is not the source `{}` compiles",
            wgsl.display(),
            shader.name
        );
        let rust = std::fs::read_to_string(&rs).unwrap();
        assert!(
            rust.contains(&format!("shaders/{}.wgsl\")", shader.name)),
            "{} does not include its shader",
            rs.display()
        );
        assert!(
            owned.insert(format!("{}.wgsl", shader.name)),
            "{} twice",
            shader.name
        );
    }
    for piece in softsub::backend::gpu::kernel::ALL_PIECES {
        let wgsl = root.join(format!("shaders/{}.wgsl", piece.name));
        assert_eq!(
            std::fs::read_to_string(&wgsl).unwrap(),
            piece.source,
            "{} is not the piece `{}`",
            wgsl.display(),
            piece.name
        );
        assert!(
            ALL_SHADERS
                .iter()
                .any(|s| s.pieces.iter().any(|p| p.name == piece.name)),
            "no kernel includes the piece {}",
            piece.name
        );
        assert!(
            owned.insert(format!("{}.wgsl", piece.name)),
            "{} twice",
            piece.name
        );
    }
    owned.insert("render_common.wgsl".to_string());
    let common_rs = std::fs::read_to_string(root.join("src/render/common.rs")).unwrap();
    assert!(
        common_rs.contains("shaders/render_common.wgsl\")"),
        "render prelude owner"
    );
    for name in RENDER_SHADERS {
        let rs = root.join(format!("src/render/{name}.rs"));
        let rust = std::fs::read_to_string(&rs).unwrap();
        assert!(
            rust.contains(&format!("shaders/render_{name}.wgsl\")")),
            "{} does not include shaders/render_{name}.wgsl",
            rs.display()
        );
        owned.insert(format!("render_{name}.wgsl"));
    }
    let files: BTreeSet<String> = std::fs::read_dir(root.join("shaders"))
        .unwrap()
        .map(|f| f.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(files, owned, "shaders/ holds a file no kernel owns");
}
