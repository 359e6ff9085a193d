//! Scene-file validation: every rule of `shared/spec/scene-format.md` and the parser's
//! documented choices, through the public entry point `softsub::scene::parse_scene_str`.

use std::path::{Path, PathBuf};

use crate::common;

use proptest::prelude::*;
use softsub::scene::{
    FunctionShape, InteractionsDesc, ObjectShape, SceneDesc, SceneError, load_scene,
    parse_scene_str,
};

fn path() -> &'static Path {
    Path::new("scenes/test.scene")
}

fn parse(text: &str) -> Result<SceneDesc, SceneError> {
    parse_scene_str(text, path())
}

fn ok(text: &str) -> SceneDesc {
    match parse(text) {
        Ok(s) => s,
        Err(e) => panic!("expected Ok, got: {e}"),
    }
}

/// Parses, expects an error, checks its line and that the message contains every
/// fragment; returns the message.
fn err_at(text: &str, line: usize, fragments: &[&str]) -> String {
    let e = match parse(text) {
        Ok(_) => panic!("expected an error containing {fragments:?}"),
        Err(e) => e,
    };
    let msg = e.to_string();
    assert_eq!(e.line(), Some(line), "wrong line in: {msg}");
    assert!(
        msg.starts_with(&format!("scenes/test.scene:{line}:")),
        "{msg}"
    );
    for f in fragments {
        assert!(msg.contains(f), "missing {f:?} in: {msg}");
    }
    msg
}

use common::SPEC_EXAMPLE;

/// A minimal valid fluid scene to mutate in tests: `{}` is replaced.
fn with_fluid(fluid_attrs: &str, body: &str) -> String {
    format!("<Scene>\n<Fluid Name=\"f\" {fluid_attrs}>{body}</Fluid>\n</Scene>\n")
}

// ------------------------------------------------------------------ valid scenes

#[test]
fn spec_example_loads() {
    let s = ok(SPEC_EXAMPLE);
    assert_eq!(s.name, "honey");
    assert_eq!((s.frames_per_second, s.frames, s.substeps), (24.0, 120, 8));
    let cam = s.camera.as_ref().unwrap();
    assert_eq!(cam.eye, [0.0, 12.0, 40.0]);
    assert_eq!(cam.vertical_angle, -10.0);
    let env = s.environment.as_ref().unwrap();
    assert_eq!((env.width, env.height, env.depth), (40.0, 40.0, 40.0));
    assert!(env.reflective);
    assert_eq!(s.gravity, [0.0, -9.81, 0.0]);
    assert_eq!(
        s.interactions.fluid_fluid,
        InteractionsDesc::default().fluid_fluid
    );
    assert_eq!(
        s.interactions.fluid_object,
        InteractionsDesc::default().fluid_object
    );
    assert_eq!(s.interactions.pairs.len(), 1);
    let pair = &s.interactions.pairs[0];
    assert_eq!((pair.a.as_str(), pair.b.as_str()), ("honey", "oil"));
    assert_eq!(
        pair.interaction.function.shape,
        FunctionShape::LennardJones {
            amplitude: 0.5,
            finite_distance: 0.9
        }
    );
    assert_eq!(pair.interaction.function.distance, 1.2);
    assert_eq!(pair.interaction.damping, 0.1);

    assert_eq!(s.fluids.len(), 2);
    let honey = &s.fluids[0];
    assert_eq!(
        honey.positions,
        vec![[0.0, 5.0, 0.0], [1.0, 5.0, 0.0], [0.0, 6.0, 0.0]]
    );
    assert_eq!(honey.colour, [1.0, 0.7, 0.1]);
    assert_eq!(
        honey.function.shape,
        FunctionShape::LennardJones {
            amplitude: 2.0,
            finite_distance: 1.0
        }
    );
    assert_eq!(honey.function.distance, 1.6);
    assert_eq!(
        (honey.function.minimum_force, honey.function.maximum_force),
        (-2.0, 20.0)
    );
    let oil = &s.fluids[1];
    assert_eq!(oil.positions.len(), 11 * 11 * 11);
    for p in &oil.positions {
        assert!(p[0] >= -5.05 && p[0] <= 5.05 && p[1] >= 9.95 && p[1] <= 20.05);
    }
    assert_eq!(s.fluid_particle_count(), 3 + 1331);

    assert_eq!(s.objects.len(), 2);
    let ball = &s.objects[0];
    assert_eq!(ball.shape, ObjectShape::Sphere { radius: 2.0 });
    assert_eq!(ball.initial_position, [0.0, 15.0, 0.0]);
    assert_eq!(
        (ball.normal_attenuation, ball.tangent_attenuation, ball.mass),
        (0.6, 0.8, 10.0)
    );
    assert!(ball.is_dynamic);
    let post = &s.objects[1];
    assert_eq!(
        post.shape,
        ObjectShape::Mesh {
            filename: PathBuf::from("scenes/postGeo/post.obj")
        }
    );
    assert_eq!(post.initial_rotation, [0.0, 45.0, 0.0]);
    assert!(!post.is_dynamic);
}

/// A second realistic scene: dough dropped on a static box, Windows line endings,
/// comments, a jittered sphere and a per-pair override between the dough and the box.
/// (The `\` line continuations drop the leading spaces of each line.)
const DOUGH: &str = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\r\n\
<!-- dough drop -->\r\n\
<Scene FramesPerSecond=\"30\" Frames=\"60\" Substeps=\"16\">\r\n\
  <Environment Width=\"20\" Height=\"30\" Depth=\"20\" Reflective=\"false\"/>\r\n\
  <Fluid Name=\"dough\" InteractionDistance=\"1.8\" Amplitude=\"3\" FiniteDistance=\"1.1\"\r\n\
         MinimumForce=\"-4\" MaximumForce=\"30\" Viscosity=\"2.5\" InitialSpeed=\"0 -2 0\"\r\n\
         ParticleMass=\"0.5\" Colour=\"0.9 0.8 0.6\">\r\n\
    <Sphere Center=\"0 15 0\" Radius=\"3\" Spacing=\"1\" Jitter=\"0.1\" Seed=\"42\"/>\r\n\
  </Fluid>\r\n\
  <Object Name=\"table\" Shape=\"Box\" Width=\"10\" Height=\"1\" Depth=\"10\"\r\n\
          InitialPosition=\"0 5 0\" IsDynamic=\"false\" Mass=\"50\"/>\r\n\
  <Interactions>\r\n\
    <Pair A=\"table\" B=\"dough\" Intercept=\"12\" Slope=\"-8\" Damping=\"0.5\"/>\r\n\
  </Interactions>\r\n\
</Scene>\r\n";

#[test]
fn dough_scene_loads() {
    let s = ok(DOUGH);
    assert_eq!(s.name, "test");
    assert_eq!((s.frames_per_second, s.frames, s.substeps), (30.0, 60, 16));
    assert!((s.dt() - 1.0 / 480.0).abs() < 1e-15);
    assert!(!s.environment.as_ref().unwrap().reflective);
    let dough = &s.fluids[0];
    // Lattice points within radius 3 of the centre: 123.
    assert_eq!(dough.positions.len(), 123);
    for p in &dough.positions {
        let d = ((p[0]).powi(2) + (p[1] - 15.0).powi(2) + p[2].powi(2)).sqrt();
        assert!(d <= 3.0 + 0.1 * 3f64.sqrt() + 1e-9);
    }
    assert_eq!(dough.particle_mass, 0.5);
    assert_eq!(dough.initial_speed, [0.0, -2.0, 0.0]);
    let pair = &s.interactions.pairs[0].interaction;
    assert_eq!(
        pair.function.shape,
        FunctionShape::Linear {
            intercept: 12.0,
            slope: -8.0
        }
    );
    assert_eq!(pair.function.distance, 1.5, "FluidObject's distance");
    assert_eq!(pair.damping, 0.5);
    // An error on a CRLF line is still on the right line and column.
    let bad = DOUGH.replace("Viscosity=\"2.5\"", "Viscosity=\"-2.5\"");
    let m = err_at(&bad, 6, &["`Viscosity` = \"-2.5\"", ">= 0"]);
    assert!(m.starts_with("scenes/test.scene:6:37:"), "{m}");
}

#[test]
fn parameter_table_renders_as_markdown() {
    let md = softsub::scene::params::markdown_table();
    assert!(md.starts_with("| Element | Attribute |"));
    for p in softsub::scene::params::PARAMS {
        assert!(md.contains(&format!("| `{}` | `{}` |", p.element, p.name)));
    }
}

#[test]
fn jitter_is_reproducible_from_seed() {
    let a = ok(SPEC_EXAMPLE);
    let b = ok(SPEC_EXAMPLE);
    assert_eq!(a.fluids[1].positions, b.fluids[1].positions);
    let c = ok(&SPEC_EXAMPLE.replace("Seed=\"7\"", "Seed=\"8\""));
    assert_ne!(a.fluids[1].positions, c.fluids[1].positions);
}

#[test]
fn minimal_scene_defaults() {
    let s = ok("<Scene/>");
    assert_eq!(s.name, "test");
    assert_eq!((s.frames_per_second, s.frames, s.substeps), (24.0, 120, 8));
    assert!(s.camera.is_none());
    assert!(s.environment.is_none());
    assert_eq!(s.gravity, [0.0, -9.81, 0.0]);
    assert_eq!(s.interactions, InteractionsDesc::default());
    assert!(s.fluids.is_empty() && s.objects.is_empty());
}

#[test]
fn environment_defaults() {
    let s = ok(r#"<Scene><Environment Width="10" Height="5" Depth="8"/></Scene>"#);
    let e = s.environment.unwrap();
    assert!(e.reflective);
    assert_eq!((e.normal_attenuation, e.tangent_attenuation), (0.5, 0.9));
    assert_eq!(e.min(), [-5.0, 0.0, -4.0]);
    assert_eq!(s.gravity, [0.0, -9.81, 0.0]);
    let s = ok(r#"<Scene><Environment Width="10" Height="5" Depth="8" Gravity="0 0 0"/></Scene>"#);
    assert_eq!(s.gravity, [0.0; 3]);
}

#[test]
fn fluid_defaults_and_empty_fluid() {
    let s = ok(r#"<Scene><Fluid Name="empty"/><Fluid Name="zero" NumberOfParticles="0"/></Scene>"#);
    let f = &s.fluids[0];
    assert!(f.positions.is_empty());
    assert_eq!(
        f.function.shape,
        FunctionShape::LennardJones {
            amplitude: 2.0,
            finite_distance: 1.0
        }
    );
    assert_eq!(f.function.distance, 1.6);
    assert_eq!(
        (f.function.minimum_force, f.function.maximum_force),
        (-2.0, 20.0)
    );
    assert_eq!(f.viscosity, 0.5);
    assert_eq!(f.initial_speed, [0.0; 3]);
    assert_eq!(f.particle_size, 1.0);
    assert_eq!(f.colour, [1.0; 3]);
    assert_eq!(f.particle_mass, 1.0);
    assert!(s.fluids[1].positions.is_empty());
}

#[test]
fn object_defaults_and_shapes() {
    let s = ok(r#"<Scene>
  <Object Name="a" Shape="Box" Width="1" Height="2" Depth="3"/>
  <Object Name="b" Shape="Cylinder" Radius="1" Height="2"/>
  <Object Name="c" Shape="Cone" Radius="1" Height="2"/>
  <Object Name="d" Filename="/abs/d.obj"/>
</Scene>"#);
    let a = &s.objects[0];
    assert_eq!(
        a.shape,
        ObjectShape::Box {
            width: 1.0,
            height: 2.0,
            depth: 3.0
        }
    );
    assert_eq!((a.particle_size, a.uniform_scale, a.mass), (0.5, 1.0, 1.0));
    assert_eq!((a.normal_attenuation, a.tangent_attenuation), (0.5, 0.9));
    assert_eq!(a.initial_angular_velocity, [0.0; 3]);
    assert!(a.is_dynamic);
    assert_eq!(
        s.objects[1].shape,
        ObjectShape::Cylinder {
            radius: 1.0,
            height: 2.0
        }
    );
    assert_eq!(
        s.objects[2].shape,
        ObjectShape::Cone {
            radius: 1.0,
            height: 2.0
        }
    );
    assert_eq!(
        s.objects[3].shape,
        ObjectShape::Mesh {
            filename: PathBuf::from("/abs/d.obj")
        }
    );
}

#[test]
fn generators_in_file_order() {
    let s = ok(&with_fluid(
        "",
        r#"<Sphere Center="100 0 0" Radius="1" Spacing="1"/>
           <Box Min="0 0 0" Max="9 9 9" Spacing="1"/>
           <Particles>7 7 7</Particles>"#,
    ));
    let p = &s.fluids[0].positions;
    assert_eq!(p.len(), 1 + 7 + 1000);
    assert_eq!(p[0], [7.0, 7.0, 7.0], "Particles text first");
    assert_eq!(
        p[1],
        [100.0, 0.0, -1.0],
        "then the sphere, x fastest then y then z"
    );
    assert_eq!(p[8], [0.0, 0.0, 0.0], "then the box");
    assert_eq!(p[9], [1.0, 0.0, 0.0]);
    assert_eq!(p[1007], [9.0, 9.0, 9.0]);
    // NumberOfParticles, when given, must be the total.
    ok(&with_fluid(
        r#"NumberOfParticles="1000""#,
        r#"<Box Min="0 0 0" Max="9 9 9" Spacing="1"/>"#,
    ));
}

#[test]
fn particles_any_whitespace_and_booleans() {
    let s = ok(&with_fluid(
        r#"NumberOfParticles="2""#,
        "<Particles>\n 1e-3\t2 3\r\n\n-4 .5 6.</Particles>",
    ));
    assert_eq!(
        s.fluids[0].positions,
        vec![[1e-3, 2.0, 3.0], [-4.0, 0.5, 6.0]]
    );
    let s = ok(
        r#"<Scene><Environment Width="1" Height="1" Depth="1" Reflective="0"/>
                  <Object Name="o" Shape="Sphere" Radius="1" IsDynamic="0"/></Scene>"#,
    );
    assert!(!s.environment.unwrap().reflective);
    assert!(!s.objects[0].is_dynamic);
}

#[test]
fn xml_comments_declaration_and_cdata() {
    let s = ok(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- a scene -->\n<Scene>\
                <Fluid Name=\"f\"><Particles><![CDATA[1 2 3]]> 4 5 6</Particles></Fluid></Scene>",
    );
    assert_eq!(s.fluids[0].positions.len(), 2);
}

#[test]
fn byte_order_mark_and_doctype() {
    ok("\u{feff}<?xml version=\"1.0\"?><!DOCTYPE Scene><Scene>\n</Scene>");
    let e = parse("\u{feff}<Scene>\n<Fluid/></Scene>").unwrap_err();
    assert_eq!((e.line(), e.column()), (Some(2), Some(1)), "{e}");
}

#[test]
fn global_interactions_override_defaults() {
    let s = ok(r#"<Scene><Interactions>
  <FluidFluid Distance="2"/>
  <FluidObject Function="LennardJones" Amplitude="1" FiniteDistance="0.8" MaximumForce="3" Damping="0.2"/>
</Interactions></Scene>"#);
    let ff = s.interactions.fluid_fluid;
    assert_eq!(ff.function.distance, 2.0);
    assert_eq!(
        ff.function.shape,
        FunctionShape::Linear {
            intercept: 10.0,
            slope: -10.0
        }
    );
    let fo = s.interactions.fluid_object;
    assert_eq!(
        fo.function.shape,
        FunctionShape::LennardJones {
            amplitude: 1.0,
            finite_distance: 0.8
        }
    );
    assert_eq!(fo.function.distance, 1.5);
    assert_eq!(
        (fo.function.minimum_force, fo.function.maximum_force),
        (0.0, 3.0)
    );
    assert_eq!(fo.damping, 0.2);
}

#[test]
fn pairs_default_to_the_overridden_interaction() {
    // Interactions before the fluids it names: allowed (any order).
    let s = ok(r#"<Scene>
  <Interactions>
    <Pair A="a" B="ball" Slope="-2"/>
    <Pair A="a" B="b" MaximumForce="9"/>
    <Pair A="a" B="a" Amplitude="7"/>
  </Interactions>
  <Fluid Name="a"/><Fluid Name="b"/>
  <Object Name="ball" Shape="Sphere" Radius="1"/>
</Scene>"#);
    let pairs = &s.interactions.pairs;
    assert_eq!(
        pairs[0].interaction.function.shape,
        FunctionShape::Linear {
            intercept: 7.5,
            slope: -2.0
        }
    );
    assert_eq!(pairs[0].interaction.function.distance, 1.5);
    assert_eq!(
        pairs[1].interaction.function.shape,
        FunctionShape::Linear {
            intercept: 10.0,
            slope: -10.0
        }
    );
    assert_eq!(pairs[1].interaction.function.maximum_force, 9.0);
    // A == B replaces the fluid's own (Lennard-Jones) function.
    let own = &pairs[2].interaction.function;
    assert_eq!(
        own.shape,
        FunctionShape::LennardJones {
            amplitude: 7.0,
            finite_distance: 1.0
        }
    );
    assert_eq!(own.distance, 1.6);
}

#[test]
fn load_scene_reads_files_and_reports_io_errors() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("jelly.scene");
    std::fs::write(
        &file,
        r#"<Scene><Object Name="o" Filename="geo/o.obj"/></Scene>"#,
    )
    .unwrap();
    let s = load_scene(&file).unwrap();
    assert_eq!(s.name, "jelly");
    assert_eq!(
        s.objects[0].shape,
        ObjectShape::Mesh {
            filename: dir.path().join("geo/o.obj")
        }
    );

    let missing = dir.path().join("nope.scene");
    let e = load_scene(&missing).unwrap_err();
    assert!(matches!(e, SceneError::Io { .. }));
    assert!(e.to_string().contains("nope.scene"), "{e}");

    let bad = dir.path().join("bad.scene");
    std::fs::write(&bad, b"<Scene>\n<Fluid Name=\"\xff\"/></Scene>").unwrap();
    let e = load_scene(&bad).unwrap_err();
    assert!(matches!(e, SceneError::Encoding { .. }), "{e}");
    assert_eq!(e.line(), Some(2));
}

// ------------------------------------------------------------------ XML and structure

#[test]
fn malformed_xml() {
    err_at("<Scene>\n  <Fluid Name=\"a\">\n</Scene>", 3, &["XML error"]);
    err_at("<Scene>\n<Fluid Name=\"a\"", 2, &["XML error"]);
    err_at(
        "<Scene>\n\n<Fluid Name=\"a\" Name=\"b\"/></Scene>",
        3,
        &["XML error"],
    );
    err_at("<Scene>\n<Fluid Name=a/></Scene>", 2, &["XML error"]);
    err_at(
        "<Scene>\n<Fluid Name=\"a\">\n",
        3,
        &["not closed", "<Fluid>"],
    );
    err_at("", 1, &["no root element"]);
    err_at("<Scene/>\n<Scene/>", 2, &["only one <Scene>"]);
    err_at("<Scene>\n hello </Scene>", 1, &["unexpected text", "hello"]);
    err_at("<Scene/>\njunk", 1, &["unexpected text", "junk"]);
}

#[test]
fn root_must_be_scene() {
    err_at(
        "<!-- c -->\n<Frame Number=\"1\"/>",
        2,
        &["<Frame>", "root element must be <Scene>"],
    );
}

#[test]
fn unknown_and_misplaced_elements() {
    let m = err_at(
        "<Scene>\n  <Fluid Name=\"a\"/>\n  <Liquid/>\n</Scene>",
        3,
        &["<Liquid>", "unknown element"],
    );
    assert!(m.contains("scenes/test.scene:3:3:"), "{m}");
    err_at(
        "<Scene>\n<Fluid Name=\"a\">\n<Pair A=\"a\" B=\"a\"/></Fluid></Scene>",
        3,
        &["<Pair>", "unknown element"],
    );
    err_at(
        "<Scene>\n<Interactions>\n<Box/></Interactions></Scene>",
        3,
        &["<Box>", "allowed: <FluidFluid>, <FluidObject>, <Pair>"],
    );
    err_at(
        "<Scene>\n<Camera>\n<Eye/></Camera></Scene>",
        3,
        &["<Eye>", "allowed: none"],
    );
}

#[test]
fn duplicate_singletons() {
    for el in [
        "Camera",
        "Environment Width=\"1\" Height=\"1\" Depth=\"1\"",
        "Interactions",
    ] {
        let text = format!("<Scene>\n<{el}/>\n<{el}/>\n</Scene>");
        err_at(&text, 3, &["duplicate element", "first is at line 2"]);
    }
    for el in ["FluidFluid", "FluidObject"] {
        let text = format!("<Scene><Interactions>\n<{el}/>\n<{el}/>\n</Interactions></Scene>");
        err_at(&text, 3, &["duplicate element", &format!("<{el}>")]);
    }
    err_at(
        &with_fluid("", "\n<Particles/>\n<Particles/>"),
        4,
        &["duplicate element", "<Particles>"],
    );
}

// ------------------------------------------------------------------ attributes

#[test]
fn unknown_attribute_misspelt_viscosity() {
    let text = "<Scene>\n  <Fluid Name=\"honey\"\n         Viscocity=\"0.5\"/>\n</Scene>";
    let m = err_at(
        text,
        3,
        &[
            "<Fluid Name=\"honey\">",
            "`Viscocity`",
            "unknown attribute",
            "known: Name, InteractionDistance",
        ],
    );
    assert!(
        m.starts_with("scenes/test.scene:3:10:"),
        "points at the attribute: {m}"
    );
    err_at(
        "<Scene>\n<Particles/>\n</Scene>",
        2,
        &["<Particles>", "unknown element"],
    );
    err_at(
        &with_fluid("", "<Particles Count=\"3\"/>"),
        2,
        &["`Count`", "takes no attributes"],
    );
    err_at(
        "<Scene Frame=\"3\"/>",
        1,
        &["<Scene>", "`Frame`", "unknown attribute"],
    );
    err_at(
        "<Scene><Interactions Foo=\"1\"/></Scene>",
        1,
        &["<Interactions>", "`Foo`"],
    );
}

#[test]
fn missing_required_attributes() {
    err_at(
        "<Scene>\n<Fluid/>\n</Scene>",
        2,
        &["<Fluid>", "`Name`", "missing required attribute"],
    );
    err_at(
        "<Scene>\n<Object Shape=\"Sphere\" Radius=\"1\"/>\n</Scene>",
        2,
        &["<Object>", "`Name`", "missing"],
    );
    err_at(
        "<Scene>\n<Environment Width=\"1\" Depth=\"1\"/>\n</Scene>",
        2,
        &["`Height`", "missing required"],
    );
    err_at(
        &with_fluid("", "\n<Box Min=\"0 0 0\" Max=\"1 1 1\"/>"),
        3,
        &["<Box>", "`Spacing`", "missing"],
    );
    err_at(
        &with_fluid("", "\n<Box Min=\"0 0 0\" Spacing=\"1\"/>"),
        3,
        &["`Max`", "missing"],
    );
    err_at(
        &with_fluid("", "\n<Sphere Center=\"0 0 0\" Spacing=\"1\"/>"),
        3,
        &["<Sphere>", "`Radius`", "missing"],
    );
    err_at(
        &with_fluid("", "\n<Mesh Spacing=\"1\"/>"),
        3,
        &["<Mesh>", "`Filename`", "missing"],
    );
    err_at(
        "<Scene><Fluid Name=\"a\"/><Interactions>\n<Pair A=\"a\"/></Interactions></Scene>",
        2,
        &["<Pair A=\"a\">", "`B`", "missing"],
    );
}

#[test]
fn object_geometry_rules() {
    err_at(
        "<Scene>\n<Object Name=\"o\"/></Scene>",
        2,
        &[
            "<Object Name=\"o\">",
            "missing geometry",
            "Filename",
            "Shape",
        ],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Filename=\"a.obj\" Shape=\"Sphere\" Radius=\"1\"/></Scene>",
        2,
        &["`Shape`", "either Filename or Shape, not both"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Torus\"/></Scene>",
        2,
        &["`Shape` = \"Torus\"", "one of Sphere, Box, Cylinder, Cone"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Sphere\"/></Scene>",
        2,
        &["`Radius`", "missing", "Shape=\"Sphere\""],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Box\" Width=\"1\" Height=\"1\"/></Scene>",
        2,
        &["`Depth`", "missing"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Cone\" Radius=\"1\"/></Scene>",
        2,
        &["`Height`", "missing"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Box\" Width=\"1\" Height=\"1\" Depth=\"1\" Radius=\"2\"/></Scene>",
        2,
        &["`Radius` = \"2\"", "does not apply"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Filename=\"a.obj\" Radius=\"2\"/></Scene>",
        2,
        &["`Radius`", "does not apply"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Filename=\"\"/></Scene>",
        2,
        &["`Filename`", "must not be empty"],
    );
}

#[test]
fn bad_numbers() {
    let m = err_at(
        &with_fluid("Viscosity=\"-1\"", ""),
        2,
        &["<Fluid Name=\"f\"> attribute `Viscosity` = \"-1\": must be >= 0"],
    );
    assert!(m.starts_with("scenes/test.scene:2:17:"), "{m}");
    err_at(
        &with_fluid("Viscosity=\"abc\"", ""),
        2,
        &["\"abc\"", "not a number"],
    );
    err_at(
        &with_fluid("Viscosity=\"0,5\"", ""),
        2,
        &["\"0,5\"", "decimal point"],
    );
    err_at(
        &with_fluid("Amplitude=\"NaN\"", ""),
        2,
        &["\"NaN\"", "finite"],
    );
    err_at(
        &with_fluid("MaximumForce=\"inf\"", ""),
        2,
        &["\"inf\"", "finite"],
    );
    err_at(
        &with_fluid("MaximumForce=\"1e999\"", ""),
        2,
        &["\"1e999\"", "finite"],
    );
    err_at(
        &with_fluid("Amplitude=\"-2\"", ""),
        2,
        &["`Amplitude`", ">= 0"],
    );
    err_at(
        &with_fluid("InteractionDistance=\"0\"", ""),
        2,
        &["`InteractionDistance` = \"0\"", "> 0"],
    );
    err_at(
        &with_fluid("FiniteDistance=\"-1\"", ""),
        2,
        &["`FiniteDistance`", "> 0"],
    );
    err_at(
        &with_fluid("ParticleSize=\"-1\"", ""),
        2,
        &["`ParticleSize`", "> 0"],
    );
    err_at(
        &with_fluid("ParticleMass=\"0\"", ""),
        2,
        &["`ParticleMass`", "> 0"],
    );
    err_at(
        &with_fluid("InitialSpeed=\"1 2\"", ""),
        2,
        &["`InitialSpeed` = \"1 2\"", "3 numbers"],
    );
    err_at(
        &with_fluid("InitialSpeed=\"1 2 3 4\"", ""),
        2,
        &["3 numbers", "found 4"],
    );
    err_at(
        &with_fluid("InitialSpeed=\"1 nan 3\"", ""),
        2,
        &["`nan`", "finite"],
    );
    err_at(
        &with_fluid("Colour=\"1 2 0\"", ""),
        2,
        &["`Colour`", "[0, 1]"],
    );
    err_at(
        &with_fluid("NumberOfParticles=\"-1\"", ""),
        2,
        &["\"-1\"", "integer >= 0"],
    );
    err_at(
        &with_fluid("NumberOfParticles=\"2.5\"", ""),
        2,
        &["\"2.5\"", "integer"],
    );
}

#[test]
fn bad_scene_values() {
    err_at(
        "<Scene Substeps=\"0\"/>",
        1,
        &["`Substeps` = \"0\"", "integer >= 1"],
    );
    err_at("<Scene Substeps=\"2.5\"/>", 1, &["`Substeps`", "integer"]);
    err_at(
        "<Scene Frames=\"-1\"/>",
        1,
        &["`Frames` = \"-1\"", "integer"],
    );
    err_at(
        "<Scene FramesPerSecond=\"0\"/>",
        1,
        &["`FramesPerSecond`", "> 0"],
    );
    err_at("<Scene Name=\"\"/>", 1, &["`Name`", "must not be empty"]);
    err_at("<Scene Name=\"a/b\"/>", 1, &["`Name` = \"a/b\"", "/"]);
    assert_eq!(ok("<Scene Frames=\"0\"/>").frames, 0);
}

#[test]
fn bad_environment_and_object_values() {
    err_at(
        "<Scene>\n<Environment Width=\"-1\" Height=\"1\" Depth=\"1\"/></Scene>",
        2,
        &["`Width` = \"-1\"", "> 0"],
    );
    err_at(
        "<Scene>\n<Environment Width=\"1\" Height=\"1\" Depth=\"1\" NormalAttenuation=\"1.5\"/></Scene>",
        2,
        &["`NormalAttenuation` = \"1.5\"", "[0, 1]"],
    );
    err_at(
        "<Scene>\n<Environment Width=\"1\" Height=\"1\" Depth=\"1\" Reflective=\"yes\"/></Scene>",
        2,
        &["`Reflective` = \"yes\"", "true, false, 1 or 0"],
    );
    let obj = |attrs: &str| {
        format!("<Scene>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\" {attrs}/></Scene>")
    };
    err_at(&obj("Mass=\"0\""), 2, &["`Mass`", "> 0"]);
    err_at(&obj("UniformScale=\"-2\""), 2, &["`UniformScale`", "> 0"]);
    err_at(&obj("ParticleSize=\"0\""), 2, &["`ParticleSize`", "> 0"]);
    err_at(
        &obj("TangentAttenuation=\"-0.1\""),
        2,
        &["`TangentAttenuation`", "[0, 1]"],
    );
    err_at(&obj("IsDynamic=\"True\""), 2, &["`IsDynamic` = \"True\""]);
    err_at(
        &obj("InitialRotation=\"0 0\""),
        2,
        &["`InitialRotation`", "3 numbers"],
    );
    err_at(
        "<Scene>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"-1\"/></Scene>",
        2,
        &["`Radius` = \"-1\"", "> 0"],
    );
}

#[test]
fn minimum_force_above_maximum() {
    err_at(
        &with_fluid("MinimumForce=\"5\" MaximumForce=\"2\"", ""),
        2,
        &[
            "`MinimumForce` = \"5\"",
            "MinimumForce (5) must be <= MaximumForce (2)",
        ],
    );
    // Only one given: the other's default takes part, and both values are named.
    err_at(
        &with_fluid("MaximumForce=\"-3\"", ""),
        2,
        &["`MaximumForce` = \"-3\"", "(-2)", "(-3)"],
    );
    err_at(
        "<Scene><Interactions>\n<FluidFluid MinimumForce=\"6\"/></Interactions></Scene>",
        2,
        &[
            "<FluidFluid>",
            "MinimumForce (6) must be <= MaximumForce (5)",
        ],
    );
}

// ------------------------------------------------------------------ generators

#[test]
fn generator_rules() {
    err_at(
        &with_fluid("", "\n<Box Min=\"0 5 0\" Max=\"1 1 1\" Spacing=\"1\"/>"),
        3,
        &["<Box>", "`Min`", "on y Min = 5 > Max = 1"],
    );
    err_at(
        &with_fluid("", "\n<Box Min=\"0 0 0\" Max=\"1 1 1\" Spacing=\"0\"/>"),
        3,
        &["`Spacing` = \"0\"", "> 0"],
    );
    err_at(
        &with_fluid("", "\n<Box Min=\"0 0 0\" Max=\"1 1 1\" Spacing=\"-1\"/>"),
        3,
        &["`Spacing` = \"-1\"", "> 0"],
    );
    err_at(
        &with_fluid(
            "",
            "\n<Box Min=\"0 0 0\" Max=\"1 1 1\" Spacing=\"1\" Jitter=\"0.6\"/>",
        ),
        3,
        &["`Jitter` = \"0.6\"", "[0, 0.5]"],
    );
    err_at(
        &with_fluid(
            "",
            "\n<Box Min=\"0 0 0\" Max=\"1 1 1\" Spacing=\"1\" Seed=\"-1\"/>",
        ),
        3,
        &["`Seed`", "integer"],
    );
    err_at(
        &with_fluid(
            "",
            "\n<Sphere Center=\"0 0 0\" Radius=\"0\" Spacing=\"1\"/>",
        ),
        3,
        &["`Radius` = \"0\"", "> 0"],
    );
    err_at(
        &with_fluid("", "\n<Sphere Center=\"0 0\" Radius=\"1\" Spacing=\"1\"/>"),
        3,
        &["`Center`", "3 numbers"],
    );
    err_at(
        &with_fluid(
            "",
            "\n<Box Min=\"0 0 0\" Max=\"1 1 1\" Spacing=\"1\" Filename=\"x\"/>",
        ),
        3,
        &["`Filename`", "unknown attribute"],
    );
}

#[test]
fn generator_refuses_absurd_sizes() {
    err_at(
        &with_fluid(
            "",
            "\n<Box Min=\"0 0 0\" Max=\"1000 1000 1000\" Spacing=\"0.01\"/>",
        ),
        3,
        &["<Box>", "would generate about", "particles"],
    );
    err_at(
        &with_fluid(
            "",
            "\n<Sphere Center=\"0 0 0\" Radius=\"1e9\" Spacing=\"1e-9\"/>",
        ),
        3,
        &["<Sphere>", "would generate about"],
    );
    // The limit is for the whole scene, not per generator.
    let big = "<Box Min=\"0 0 0\" Max=\"299 299 299\" Spacing=\"1\"/>"; // 27 M each
    let text = format!(
        "<Scene>\n<Fluid Name=\"a\">{big}</Fluid>\n<Fluid Name=\"b\">\n{big}</Fluid></Scene>"
    );
    err_at(
        &text,
        4,
        &["would generate about 27000000", "still allowed"],
    );
}

#[test]
fn mesh_generator_names_a_missing_file() {
    err_at(
        &with_fluid("", "\n<Mesh Filename=\"geo/blob.obj\" Spacing=\"0.5\"/>"),
        3,
        &["<Mesh>", "cannot fill mesh", "scenes/geo/blob.obj"],
    );
}

// ------------------------------------------------------------------ particle counts

#[test]
fn particle_counts() {
    err_at(
        &with_fluid("", "\n<Particles>1 2 3 4</Particles>"),
        3,
        &["<Particles>", "4 numbers", "multiple of 3"],
    );
    err_at(
        &with_fluid(
            "NumberOfParticles=\"3\"",
            "\n<Particles>1 2 3 4 5 6</Particles>",
        ),
        3,
        &["NumberOfParticles = 3", "holds 2 points"],
    );
    err_at(
        &with_fluid("NumberOfParticles=\"5\"", ""),
        2,
        &["`NumberOfParticles` = \"5\"", "has 0 particles"],
    );
    err_at(
        &with_fluid(
            "NumberOfParticles=\"1002\"",
            "<Particles>0 0 0</Particles><Box Min=\"0 0 0\" Max=\"9 9 9\" Spacing=\"1\"/>",
        ),
        2,
        &[
            "`NumberOfParticles` = \"1002\"",
            "has 1001 particles",
            "1 from <Particles>",
            "1000 from generators",
            "not 1002",
        ],
    );
    ok(&with_fluid(
        "NumberOfParticles=\"1001\"",
        "<Particles>0 0 0</Particles><Box Min=\"0 0 0\" Max=\"9 9 9\" Spacing=\"1\"/>",
    ));
}

#[test]
fn bad_particle_token_position() {
    let text =
        "<Scene>\n<Fluid Name=\"f\">\n  <Particles>0 0 0\n    1 x2 3</Particles>\n</Fluid></Scene>";
    let m = err_at(
        text,
        4,
        &["<Particles>", "\"x2\"", "not a number", "number 5"],
    );
    assert!(m.starts_with("scenes/test.scene:4:7:"), "{m}");
    let text = "<Scene><Fluid Name=\"f\"><Particles>\n0 0 nan</Particles></Fluid></Scene>";
    err_at(text, 2, &["\"nan\"", "finite"]);
    let text = "<Scene><Fluid Name=\"f\"><Particles>\n0 0 &amp;</Particles></Fluid></Scene>";
    err_at(text, 2, &["unexpected text"]);
    let text = "<Scene><Fluid Name=\"f\"><Particles>0 0 0<Box/></Particles></Fluid></Scene>";
    err_at(text, 1, &["<Box>", "unknown element"]);
}

// ------------------------------------------------------------------ names and pairs

#[test]
fn duplicate_names() {
    err_at(
        "<Scene>\n<Fluid Name=\"x\"/>\n<Fluid Name=\"x\"/>\n</Scene>",
        3,
        &["duplicate name", "\"x\"", "line 2"],
    );
    err_at(
        "<Scene>\n<Fluid Name=\"x\"/>\n\n<Object Name=\"x\" Shape=\"Sphere\" Radius=\"1\"/>\n</Scene>",
        4,
        &["duplicate name", "a Fluid named \"x\"", "line 2"],
    );
}

const PAIR_SCENE: &str = "<Scene>\n<Fluid Name=\"a\"/>\n<Fluid Name=\"b\"/>\n\
    <Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\"/>\n<Object Name=\"p\" Shape=\"Sphere\" Radius=\"1\"/>\n\
    <Interactions>\nPAIRS</Interactions></Scene>";

fn pairs(p: &str) -> String {
    PAIR_SCENE.replace("PAIRS", p)
}

#[test]
fn pair_rules() {
    // The <Interactions> children start at line 7.
    err_at(
        &pairs("<Pair A=\"a\" B=\"c\"/>"),
        7,
        &[
            "`B` = \"c\"",
            "names no Fluid or Object",
            "known: a, b, o, p",
        ],
    );
    err_at(&pairs("<Pair A=\"o\" B=\"o\"/>"), 7, &["object and itself"]);
    err_at(&pairs("<Pair A=\"o\" B=\"p\"/>"), 7, &["two objects"]);
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\"/>\n<Pair A=\"b\" B=\"a\"/>"),
        8,
        &["duplicate Pair", "{a, b}", "line 7"],
    );
    err_at(
        "<Scene><Interactions>\n<Pair A=\"a\" B=\"b\"/></Interactions></Scene>",
        2,
        &["`A` = \"a\"", "no fluids or objects"],
    );
    ok(&pairs(
        "<Pair A=\"a\" B=\"b\"/>\n<Pair A=\"a\" B=\"a\"/>\n<Pair A=\"o\" B=\"a\"/>",
    ));
}

#[test]
fn function_rules() {
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\" Function=\"Cubic\"/>"),
        7,
        &["`Function` = \"Cubic\"", "one of Linear, LennardJones"],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\" Amplitude=\"1\"/>"),
        7,
        &["`Amplitude` = \"1\"", "does not apply", "Linear"],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"a\" Function=\"Linear\" Intercept=\"1\"/>"),
        7,
        &[
            "`Slope`",
            "missing",
            "the fluid's own function is LennardJones",
        ],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"a\" Slope=\"1\"/>"),
        7,
        &["`Slope`", "does not apply"],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\" Function=\"LennardJones\" Amplitude=\"1\"/>"),
        7,
        &["`FiniteDistance`", "missing", "FluidFluid is Linear"],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\" Distance=\"0\"/>"),
        7,
        &["`Distance` = \"0\"", "> 0"],
    );
    err_at(
        &pairs("<Pair A=\"a\" B=\"b\" Damping=\"-1\"/>"),
        7,
        &["`Damping` = \"-1\"", ">= 0"],
    );
    err_at(
        &pairs("<FluidObject Function=\"LennardJones\" Amplitude=\"1\"/>"),
        7,
        &["<FluidObject>", "`FiniteDistance`", "missing"],
    );
    err_at(
        &pairs(
            "<FluidFluid Function=\"LennardJones\" Amplitude=\"1\" FiniteDistance=\"1\" Slope=\"2\"/>",
        ),
        7,
        &["`Slope`", "does not apply"],
    );
    // A Pair follows the file's own FluidFluid, wherever it stands.
    let s = ok(&pairs(
        "<Pair A=\"a\" B=\"b\" Distance=\"3\"/>\n<FluidFluid Function=\"LennardJones\" Amplitude=\"4\" FiniteDistance=\"0.5\"/>",
    ));
    let pair = &s.interactions.pairs[0].interaction.function;
    assert_eq!(
        pair.shape,
        FunctionShape::LennardJones {
            amplitude: 4.0,
            finite_distance: 0.5
        }
    );
    assert_eq!(pair.distance, 3.0);
}

// ------------------------------------------------------------------ the container

/// One fluid of `body` (from line 4 on) in a container x [-5, 5], y [0, 10], z [-5, 5]
/// (line 2). Its particles are 4 wide: the walls hold centres, sizes do not count.
fn in_container(body: &str) -> String {
    format!(
        "<Scene>\n<Environment Width=\"10\" Height=\"10\" Depth=\"10\"/>\n\
         <Fluid Name=\"f\" ParticleSize=\"4\">\n{body}\n</Fluid>\n</Scene>\n"
    )
}

#[test]
fn particles_on_a_wall_are_inside() {
    // Corners and faces, exactly on the walls: inside (the walls move only a centre
    // past a wall, `x < min` or `x > max`).
    let s = ok(&in_container(
        "<Particles>5 0 -5  -5 10 5  0 0 0</Particles>\n\
         <Box Min=\"-5 0 -5\" Max=\"5 10 5\" Spacing=\"5\"/>\n\
         <Sphere Center=\"0 5 0\" Radius=\"5\" Spacing=\"5\"/>",
    ));
    assert_eq!(s.fluids[0].positions.len(), 3 + 27 + 7);
    // A jittered Box kept Jitter × Spacing (0.1) from the floor stays inside.
    ok(&in_container(
        "<Box Min=\"-2 0.1 -2\" Max=\"2 2 2\" Spacing=\"1\" Jitter=\"0.1\" Seed=\"3\"/>",
    ));
    // Without an <Environment> there are no walls: anything goes.
    ok(&with_fluid("", "<Particles>1e6 -1e6 0</Particles>"));
}

#[test]
fn particles_past_a_wall_are_refused_with_the_generator_and_the_side() {
    // Just past a wall: refused, at the element that made the particle.
    err_at(
        &in_container("<Particles>0 5 0  5.001 5 0</Particles>"),
        4,
        &[
            "<Fluid Name=\"f\"> <Particles>",
            "1 of 2 particles start outside the container",
            "1 right of the wall x = 5, by up to 0.001",
            "the first is particle 1 at (5.001, 5, 0)",
            "x [-5, 5], y [0, 10], z [-5, 5] (<Environment> at line 2)",
            "onto a wall at the first substep",
        ],
    );
    err_at(
        &in_container("<Particles>0 -1e-9 0</Particles>"),
        4,
        &["1 below the floor y = 0"],
    );
    // A Box reaching below the floor: its bottom layer, 5 × 5 of 5 × 4 × 5.
    let msg = err_at(
        &in_container("<Box Min=\"-1 -0.5 -1\" Max=\"1 1 1\" Spacing=\"0.5\"/>"),
        4,
        &[
            "<Fluid Name=\"f\"> <Box>",
            "25 of 100 particles start outside",
            "25 below the floor y = 0, by up to 0.5",
            "keep Min and Max inside the walls",
        ],
    );
    assert!(!msg.contains("right of"), "{msg}");
    // A jittered Box whose Min is on the floor: some particles start below it.
    err_at(
        &in_container(
            "<Box Min=\"-2 0 -2\" Max=\"2 2 2\" Spacing=\"1\" Jitter=\"0.1\" Seed=\"3\"/>",
        ),
        4,
        &["below the floor y = 0, by up to 0.", "Jitter × Spacing"],
    );
    // A Sphere through two walls at once: each side counted.
    err_at(
        &in_container("<Sphere Center=\"4 9 -4.5\" Radius=\"2\" Spacing=\"1\"/>"),
        4,
        &[
            "right of the wall x = 5, by up to 1",
            "above the ceiling y = 10, by up to 1",
            "behind the wall z = -5, by up to 1.5",
            "Center ± Radius",
        ],
    );
    // The second generator is the culprit: its line, not the fluid's.
    err_at(
        &in_container(
            "<Box Min=\"-1 1 -1\" Max=\"1 2 1\" Spacing=\"1\"/>\n\
             <Box Min=\"-1 1 4\" Max=\"1 2 6\" Spacing=\"1\"/>",
        ),
        5,
        &[
            "<Box>",
            "6 of 18 particles",
            "6 in front of the wall z = 5, by up to 1",
        ],
    );
    // The <Environment> after the fluid still bounds it.
    err_at(
        "<Scene>\n<Fluid Name=\"f\">\n<Particles>0 -1 0</Particles>\n</Fluid>\n\
         <Environment Width=\"10\" Height=\"10\" Depth=\"10\"/>\n</Scene>",
        3,
        &["below the floor", "(<Environment> at line 5)"],
    );
}

/// A container x [-5, 5], y [0, 10], z [-5, 5] with one object declared on line 3.
fn object_scene(object_attrs: &str) -> String {
    format!(
        "<Scene Name=\"o\">\n<Environment Width=\"10\" Height=\"10\" Depth=\"10\"/>\n\
         <Object Name=\"ball\" Shape=\"Sphere\" Radius=\"1\" ParticleSize=\"0.5\" {object_attrs}/>\n</Scene>\n"
    )
}

#[test]
fn dynamic_objects_past_a_wall_are_refused_static_ones_are_not() {
    use softsub::world::{World, WorldError};
    let world = |attrs: &str| World::from_scene(ok(&object_scene(attrs)), Default::default());
    // Half through the floor: a dynamic body is refused, naming it and the wall.
    let e = world("InitialPosition=\"0 0 0\"").unwrap_err();
    assert!(matches!(e, WorldError::OutsideContainer { .. }), "{e}");
    let msg = e.to_string();
    for f in [
        "object `ball` (dynamic)",
        "below the floor y = 0, by up to 0.75",
    ] {
        assert!(msg.contains(f), "missing {f:?} in: {msg}");
    }
    // Inside: accepted. The walls never move a static body: it may stand through one.
    world("InitialPosition=\"0 1 0\"").unwrap();
    world("InitialPosition=\"0 0 5\" IsDynamic=\"false\"").unwrap();

    // `check` and `run` refuse it before anything runs, at the object's InitialPosition.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("o.scene");
    std::fs::write(&file, object_scene("InitialPosition=\"4.5 5 0\"")).unwrap();
    for args in [
        vec!["check"],
        vec!["run", "--backend", "cpu", "--frames", "1", "-q", "--out"],
    ] {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_softsub"));
        cmd.args(&args);
        if args[0] == "run" {
            cmd.arg(dir.path().join("out"));
        }
        let out = cmd.arg(&file).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted it: {stderr}");
        let at = format!(
            "{}:3:66: <Object Name=\"ball\"> attribute `InitialPosition`",
            file.display()
        );
        for f in [at.as_str(), "right of the wall x = 5, by up to 0.25"] {
            assert!(stderr.contains(f), "{args:?}: missing {f:?} in: {stderr}");
        }
    }
    assert!(!dir.path().join("out").exists(), "run wrote output");
}

// ------------------------------------------------------------------ well-formed XML

#[test]
fn double_hyphen_in_a_comment_is_malformed() {
    let e = parse("<Scene>\n<!-- try --substeps 16 -->\n</Scene>").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SceneError::Xml { .. }), "{msg}");
    assert_eq!((e.line(), e.column()), (Some(2), Some(10)), "{msg}");
    assert!(msg.contains("`--` inside a comment"), "{msg}");
    // The second `--` of a comment, at its own column.
    let e = parse("<Scene>\n<!-- a - b -- c -->\n</Scene>").unwrap_err();
    assert_eq!((e.line(), e.column()), (Some(2), Some(12)), "{e}");
    // A `-` just before `-->` is `--` too.
    let e = parse("<Scene><!-- a ---></Scene>").unwrap_err();
    assert_eq!((e.line(), e.column()), (Some(1), Some(15)), "{e}");
    // Single hyphens are fine, also before the end.
    ok("<!-- a - b -x- --><Scene>\n<!-- - -->\n</Scene>");
}

/// Every scene the project ships (`scenes/`, `benches/`, and the README's annotated
/// example), read by Python's `xml.etree` (a conforming XML parser: what other tools
/// see) and by softsub.
#[test]
fn every_shipped_scene_is_well_formed_xml() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in ["scenes", "benches"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "scene") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    let manual = std::fs::read_to_string(root.join("scenes/README.md")).unwrap();
    let start = manual.find("```xml\n").expect("the annotated scene") + 7;
    let example = &manual[start..start + manual[start..].find("```").unwrap()];
    let dir = tempfile::tempdir().unwrap();
    let manual_scene = dir.path().join("manual.scene");
    std::fs::write(&manual_scene, example).unwrap();
    files.push(manual_scene);
    for f in &files {
        // softsub's own reader refuses what XML forbids (`--` in a comment included).
        softsub::scene::load_scene(f).unwrap_or_else(|e| panic!("{e}"));
    }
    let script = "import sys, xml.etree.ElementTree as ET\n\
                  bad = 0\n\
                  for p in sys.argv[1:]:\n\
                  \x20   try:\n\
                  \x20       ET.parse(p)\n\
                  \x20   except ET.ParseError as e:\n\
                  \x20       print(p + ': ' + str(e)); bad += 1\n\
                  print('parsed', len(sys.argv) - 1)\n\
                  sys.exit(1 if bad else 0)\n";
    let candidates: Vec<PathBuf> = std::env::var_os("SOFTSUB_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain(["/opt/softsub-venv/bin/python", "python3"].map(PathBuf::from))
        .collect();
    for py in &candidates {
        let Ok(out) = std::process::Command::new(py)
            .arg("-c")
            .arg(script)
            .args(&files)
            .output()
        else {
            continue;
        };
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}: not well-formed XML:\n{stdout}{}",
            py.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains(&format!("parsed {}", files.len())),
            "{stdout}"
        );
        return;
    }
    common::skip_unless_ci(
        "the conforming-XML check of the shipped scenes",
        format!("no Python found (tried {candidates:?})"),
    );
}

// ------------------------------------------------------------------ no panics

fn mutate(base: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut v = base.to_vec();
    for &(pos, op, byte) in edits {
        if v.is_empty() {
            v.push(byte);
            continue;
        }
        let i = pos % v.len();
        match op % 4 {
            0 => v[i] = byte,
            1 => v.insert(i, byte),
            2 => {
                v.remove(i);
            }
            _ => {
                // Duplicate a chunk (repeats elements and attributes).
                let end = (i + byte as usize).min(v.len());
                let chunk = v[i..end].to_vec();
                v.splice(i..i, chunk);
            }
        }
    }
    v
}

const INTERESTING: &[u8] = b"<>/=\"' \n&;!?-[]0123456789.e-+xNaN";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse(&text);
    }

    #[test]
    fn mutated_spec_example_never_panics(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), proptest::sample::select(INTERESTING)), 1..8)
    ) {
        let bytes = mutate(SPEC_EXAMPLE.as_bytes(), &edits);
        let text = String::from_utf8_lossy(&bytes);
        match parse(&text) {
            Ok(_) => {}
            Err(e) => {
                // Every error but I/O carries a position inside the text.
                let loc = e.location().cloned();
                prop_assert!(loc.is_some());
                let loc = loc.unwrap();
                prop_assert!(loc.line >= 1 && loc.line as usize <= text.lines().count().max(1) + 1);
            }
        }
    }

    #[test]
    fn mutated_attribute_values_never_panic(
        which in 0usize..64,
        value in "[-+0-9.eE naIfity,]{0,12}|\\PC{0,8}"
    ) {
        // Replace the value of the which-th attribute of the spec example.
        let mut count = 0;
        let mut out = String::new();
        let mut rest = SPEC_EXAMPLE;
        while let Some(i) = rest.find("=\"") {
            let (head, tail) = rest.split_at(i + 2);
            out.push_str(head);
            let end = tail.find('"').unwrap();
            if count == which {
                out.push_str(&value.replace(['"', '<', '&'], ""));
            } else {
                out.push_str(&tail[..end]);
            }
            count += 1;
            rest = &tail[end..];
        }
        out.push_str(rest);
        let _ = parse(&out);
    }
}
