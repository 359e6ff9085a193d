//! Output formats, checked by readers written here from the contract
//! (`shared/spec/scene-format.md`) and Maya's PDC layout, independently of the crate's
//! writer code: `.sim` through `quick-xml`, `.pdc` byte by byte.

use crate::common;
use common::readers::{check_pdc, check_sim};

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use softsub::output::{
    FluidFrame, FrameRecord, FrameWriter, ObjectFrame, OutputError, OutputFormats, OutputLayout,
    ParseFormatsError, pdc::write_pdc, sim::write_sim, write_frame_files,
};

// ---------------------------------------------------------------- test data

/// A small deterministic generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Any finite f32, from all bit patterns (subnormals, huge, tiny, -0 included).
    fn any_f32(&mut self) -> f32 {
        loop {
            let v = f32::from_bits(self.next() as u32);
            if v.is_finite() {
                return v;
            }
        }
    }
    /// A "physical" f32 in (-50, 50).
    fn coord(&mut self) -> f32 {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64 * 100.0 - 50.0) as f32
    }
}

fn fluid(name: &str, n: usize, first_id: u32, rng: &mut Rng, wild: bool) -> FluidFrame {
    let mut v = |_| {
        if wild {
            [rng.any_f32(), rng.any_f32(), rng.any_f32()]
        } else {
            [rng.coord(), rng.coord(), rng.coord()]
        }
    };
    let positions = (0..n).map(&mut v).collect();
    let velocities = (0..n).map(&mut v).collect();
    FluidFrame {
        name: name.into(),
        positions,
        velocities,
        first_id,
        ids: Vec::new(),
    }
}

fn object(name: &str, filename: &str) -> ObjectFrame {
    ObjectFrame {
        name: name.into(),
        uniform_scale: 1.25,
        position: [0.1, 3.2, -7.0],
        rotation: [0.0, 0.38268343236508984, 0.0, 0.9238795325112867],
        filename: filename.into(),
    }
}

fn frame(number: u32, fps: f64, fluids: Vec<FluidFrame>, objects: Vec<ObjectFrame>) -> FrameRecord {
    FrameRecord {
        number,
        time: number as f64 / fps,
        fluids,
        objects,
    }
}

fn layout(dir: &Path, fps: f64, formats: OutputFormats) -> OutputLayout {
    OutputLayout::new(
        &dir.join("honey.scene"),
        "honey",
        fps,
        Some(dir.join("out")),
        formats,
    )
    .unwrap()
}

/// Every file under `dir`, relative, sorted.
fn files_under(dir: &Path) -> BTreeSet<String> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeSet<String>) {
        let Ok(entries) = fs::read_dir(dir) else {
            return;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(dir, dir, &mut out);
    out
}

// ---------------------------------------------------------------- encoders

#[test]
fn sim_round_trips_every_coordinate() {
    let mut rng = Rng(0x1234_5678_9abc_def1);
    for wild in [false, true] {
        let f = frame(
            37,
            24.0,
            vec![
                fluid("honey", 500, 0, &mut rng, wild),
                fluid("mud", 7, 500, &mut rng, wild),
                fluid("empty", 0, 507, &mut rng, wild),
                fluid("one", 1, 507, &mut rng, wild),
            ],
            vec![
                object("ball", "ball.obj"),
                object("box", "honeyGeo/box.obj"),
            ],
        );
        let mut out = Vec::new();
        write_sim(&f, &mut out).unwrap();
        check_sim(std::str::from_utf8(&out).unwrap(), &f);
    }
}

#[test]
fn sim_escapes_names_and_filenames() {
    let mut rng = Rng(7);
    let f = frame(
        1,
        30.0,
        vec![fluid("a&b <\"c\"> 'd'", 3, 0, &mut rng, false)],
        vec![object("ob&<>\"j\tx", "dir with space/&weird\".obj")],
    );
    let mut out = Vec::new();
    write_sim(&f, &mut out).unwrap();
    check_sim(std::str::from_utf8(&out).unwrap(), &f);
}

#[test]
fn sim_refuses_non_finite() {
    let mut rng = Rng(9);
    let mut f = frame(2, 24.0, vec![fluid("honey", 4, 0, &mut rng, false)], vec![]);
    f.fluids[0].positions[3][1] = f32::INFINITY;
    let err = write_sim(&f, &mut Vec::new()).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidData);
}

#[test]
fn pdc_layout_for_odd_sizes() {
    let mut rng = Rng(42);
    for (n, first_id) in [(0, 0), (1, 0), (7, 0), (7, 123_456), (1, u32::MAX - 1)] {
        for wild in [false, true] {
            let f = fluid("honey", n, first_id, &mut rng, wild);
            let mut out = Vec::new();
            write_pdc(&f, &mut out).unwrap();
            assert_eq!(
                out.len(),
                28 + 2 * (4 + 8 + 4 + 24 * n) + (4 + 10 + 4 + 8 * n)
            );
            check_pdc(&out, &f);
        }
    }
}

// ---------------------------------------------------------------- layout

#[test]
fn default_layout_is_beside_the_scene() {
    let l = OutputLayout::new(
        Path::new("/scenes/honey.scene"),
        "honey",
        24.0,
        None,
        OutputFormats::default(),
    )
    .unwrap();
    assert_eq!(l.sim_dir(), Path::new("/scenes/honeySim"));
    assert_eq!(l.sim_path(1), Path::new("/scenes/honeySim/honey.0001.sim"));
    assert_eq!(l.sim_path(0), Path::new("/scenes/honeySim/honey.0000.sim"));
    assert_eq!(
        l.sim_path(120),
        Path::new("/scenes/honeySim/honey.0120.sim")
    );
    assert_eq!(
        l.sim_path(12345),
        Path::new("/scenes/honeySim/honey.12345.sim")
    );
    assert_eq!(
        l.pdc_path("honey", 1),
        Path::new("/scenes/honeySim/pdc/honey.250.pdc")
    );
    assert_eq!(
        l.pdc_path("honey", 0),
        Path::new("/scenes/honeySim/pdc/honey.0.pdc")
    );
    assert_eq!(
        l.pdc_path("mud", 10),
        Path::new("/scenes/honeySim/pdc/mud.2500.pdc")
    );
    assert_eq!(l.geo_dir(), Path::new("/scenes/honeySim/honeyGeo"));

    // A scene given by a bare file name: relative folders.
    let l = OutputLayout::new(
        Path::new("honey.scene"),
        "honey",
        24.0,
        None,
        OutputFormats::default(),
    )
    .unwrap();
    assert_eq!(l.sim_path(1), Path::new("honeySim/honey.0001.sim"));
}

#[test]
fn out_dir_replaces_the_sim_folder() {
    let l = OutputLayout::new(
        Path::new("/scenes/honey.scene"),
        "honey",
        30.0,
        Some(PathBuf::from("/runs/a")),
        OutputFormats::default(),
    )
    .unwrap();
    assert_eq!(l.sim_path(1), Path::new("/runs/a/honey.0001.sim"));
    assert_eq!(
        l.pdc_path("honey", 1),
        Path::new("/runs/a/pdc/honey.200.pdc")
    );
    assert_eq!(
        l.pdc_path("honey", 3),
        Path::new("/runs/a/pdc/honey.600.pdc")
    );
}

#[test]
fn ticks_round_to_nearest() {
    let l = |fps| {
        OutputLayout::new(
            Path::new("s.scene"),
            "s",
            fps,
            None,
            OutputFormats::default(),
        )
        .unwrap()
    };
    assert_eq!(l(24.0).tick(1), 250);
    assert_eq!(l(30.0).tick(1), 200);
    assert_eq!(l(25.0).tick(4), 960);
    // 6000/7 = 857.14…
    assert_eq!(l(7.0).tick(1), 857);
    assert_eq!(l(7.0).tick(3), 2571); // 2571.43
    assert_eq!(l(7.0).tick(4), 3429); // 3428.57
    // NTSC: 6000/29.97 = 200.2
    assert_eq!(l(29.97).tick(1), 200);
    assert_eq!(l(29.97).tick(5), 1001);
    // Strictly increasing at the highest allowed rate.
    assert_eq!(l(6000.0).tick(7), 7);
}

#[test]
fn bad_layouts_refused() {
    let new = |name: &str, fps: f64| {
        OutputLayout::new(
            Path::new("s.scene"),
            name,
            fps,
            None,
            OutputFormats::default(),
        )
    };
    for fps in [0.0, -24.0, f64::NAN, f64::INFINITY, 6001.0] {
        assert!(
            matches!(new("s", fps), Err(OutputError::InvalidFrameRate(_))),
            "{fps}"
        );
    }
    for name in ["", ".", "..", "a/b", "a\\b", "a\0b"] {
        assert!(
            matches!(new(name, 24.0), Err(OutputError::InvalidName { .. })),
            "{name:?}"
        );
    }
}

#[test]
fn formats_parse() {
    let p = |s: &str| s.parse::<OutputFormats>();
    assert_eq!(
        p("sim,pdc"),
        Ok(OutputFormats {
            sim: true,
            pdc: true,
            ..OutputFormats::NONE
        })
    );
    assert_eq!(
        p("pdc, sim"),
        Ok(OutputFormats {
            sim: true,
            pdc: true,
            ..OutputFormats::NONE
        })
    );
    assert_eq!(
        p("sim"),
        Ok(OutputFormats {
            sim: true,
            pdc: false,
            ..OutputFormats::NONE
        })
    );
    assert_eq!(
        p("pdc"),
        Ok(OutputFormats {
            sim: false,
            pdc: true,
            ..OutputFormats::NONE
        })
    );
    assert_eq!(
        p("pdc,pdc"),
        Ok(OutputFormats {
            sim: false,
            pdc: true,
            ..OutputFormats::NONE
        })
    );
    assert_eq!(p("sim,obj"), Err(ParseFormatsError::Unknown("obj".into())));
    assert_eq!(p(""), Err(ParseFormatsError::Empty));
    assert_eq!(
        p("sim,"),
        Err(ParseFormatsError::EmptyItem {
            list: "sim,".into(),
            item: 2
        })
    );
    let msg = p("SIM").unwrap_err().to_string();
    assert!(
        msg.contains("\"SIM\"") && msg.contains("sim") && msg.contains("pdc"),
        "{msg}"
    );
    for f in ["sim,pdc", "sim", "pdc"] {
        assert_eq!(p(f).unwrap().to_string(), f);
    }
}

// ---------------------------------------------------------------- atomic writes

#[test]
fn successful_write_leaves_no_temp_files() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    let mut rng = Rng(1);
    let f = frame(
        1,
        24.0,
        vec![
            fluid("honey", 7, 0, &mut rng, false),
            fluid("mud", 1, 7, &mut rng, false),
        ],
        vec![object("ball", "ball.obj")],
    );
    assert_eq!(write_frame_files(&l, &f).unwrap(), 3);
    let expected: BTreeSet<String> = [
        "out/honey.0001.sim",
        "out/pdc/honey.250.pdc",
        "out/pdc/mud.250.pdc",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(files_under(dir.path()), expected);
    // Rewriting the same frame replaces the files.
    assert_eq!(
        write_frame_files(&l.clone().with_sync(true), &f).unwrap(),
        3
    );
    assert_eq!(files_under(dir.path()), expected);
}

#[test]
fn failed_encode_leaves_nothing_under_the_final_name() {
    // The .sim encoder fails half-way through (an infinite coordinate in the last
    // fluid), after writing part of the file: the final name must not appear, and the
    // temporary file must be gone.
    let dir = tempfile::tempdir().unwrap();
    let l = layout(
        dir.path(),
        24.0,
        OutputFormats {
            sim: true,
            pdc: false,
            ..OutputFormats::NONE
        },
    );
    let mut rng = Rng(2);
    let mut f = frame(
        5,
        24.0,
        vec![fluid("honey", 20_000, 0, &mut rng, false)],
        vec![],
    );
    f.fluids[0].positions[19_999][0] = f32::NAN;
    let err = write_frame_files(&l, &f).unwrap_err();
    match &err {
        OutputError::Write { frame, path, .. } => {
            assert_eq!(*frame, 5);
            assert_eq!(path, &l.sim_path(5));
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(
        err.to_string().starts_with("cannot write frame 5 to "),
        "{err}"
    );
    assert!(
        files_under(dir.path()).is_empty(),
        "{:?}",
        files_under(dir.path())
    );
}

#[test]
fn failed_rename_leaves_no_temp_file() {
    // The final name is taken by a folder: the rename fails (even for root).
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    fs::create_dir_all(l.sim_path(3)).unwrap();
    let mut rng = Rng(3);
    let f = frame(3, 24.0, vec![fluid("honey", 7, 0, &mut rng, false)], vec![]);
    let err = write_frame_files(&l, &f).unwrap_err();
    assert!(
        matches!(err, OutputError::Write { frame: 3, .. }),
        "{err:?}"
    );
    assert!(l.sim_path(3).is_dir());
    // Only the frame's .pdc (written first, complete) is there; no temporary files.
    let expected: BTreeSet<String> = ["out/pdc/honey.750.pdc"]
        .into_iter()
        .map(String::from)
        .collect();
    assert_eq!(files_under(dir.path()), expected);
}

#[cfg(unix)]
#[test]
fn read_only_folder_fails_without_final_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    l.prepare().unwrap();
    for d in [l.sim_dir().to_path_buf(), l.pdc_dir()] {
        fs::set_permissions(&d, fs::Permissions::from_mode(0o555)).unwrap();
    }
    // Root ignores permissions (and CI runs as root): detect it; the test below that
    // root cannot bypass covers the same behaviour there.
    let privileged = fs::File::create(l.sim_dir().join("probe")).is_ok();
    let _ = fs::remove_file(l.sim_dir().join("probe"));
    if !privileged {
        let mut rng = Rng(4);
        let f = frame(
            12,
            24.0,
            vec![fluid("honey", 7, 0, &mut rng, false)],
            vec![],
        );
        let err = write_frame_files(&l, &f).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("cannot write frame 12 to "), "{msg}");
        assert!(msg.contains("ermission denied"), "{msg}");
        assert!(!l.pdc_path("honey", 12).exists());
        assert!(!l.sim_path(12).exists());
        assert!(matches!(l.prepare(), Err(OutputError::NotWritable { .. })));
    }
    for d in [l.sim_dir().to_path_buf(), l.pdc_dir()] {
        fs::set_permissions(&d, fs::Permissions::from_mode(0o755)).unwrap();
    }
}

/// A folder that cannot take files for anyone, root included: the `pdc` folder replaced
/// by a plain file after `prepare`. The frame fails naming the file, and neither its
/// `.pdc` nor its `.sim` appears (the `.sim` is written last).
#[cfg(unix)]
#[test]
fn unwritable_folder_fails_without_final_file_even_as_root() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    l.prepare().unwrap();
    fs::remove_dir(l.pdc_dir()).unwrap();
    fs::write(l.pdc_dir(), b"not a folder").unwrap();
    let mut rng = Rng(4);
    let f = frame(
        12,
        24.0,
        vec![fluid("honey", 7, 0, &mut rng, false)],
        vec![],
    );
    let err = write_frame_files(&l, &f).unwrap_err();
    let msg = err.to_string();
    // the writer names the folder it could not use (or the file it could not write)
    assert!(
        msg.starts_with("cannot create output folder ")
            || msg.starts_with("cannot write frame 12 to "),
        "{msg}"
    );
    assert!(msg.contains("pdc"), "{msg}");
    assert!(
        !l.sim_path(12).exists(),
        "the .sim of a failed frame was written"
    );
    assert_eq!(fs::read(l.pdc_dir()).unwrap(), b"not a folder");
    assert!(
        matches!(
            l.prepare(),
            Err(OutputError::CreateDir { .. } | OutputError::NotWritable { .. })
        ),
        "prepare must refuse a pdc folder that is a file"
    );
}

#[test]
fn prepare_fails_early_when_the_folder_cannot_exist() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("file"), b"x").unwrap();
    let l = OutputLayout::new(
        &dir.path().join("honey.scene"),
        "honey",
        24.0,
        Some(dir.path().join("file/sub")),
        OutputFormats::default(),
    )
    .unwrap();
    let err = l.prepare().unwrap_err();
    assert!(matches!(err, OutputError::CreateDir { .. }), "{err:?}");
    // A good folder is created, with its pdc/ folder, and left empty.
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    l.prepare().unwrap();
    assert!(l.pdc_dir().is_dir());
    assert!(files_under(&dir.path().join("out")).is_empty());
}

// ---------------------------------------------------------------- background writer

#[test]
fn frame_writer_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    l.prepare().unwrap();
    let writer = FrameWriter::start(l.clone()).unwrap();
    let mut rng = Rng(5);
    let mut frames = Vec::new();
    for n in 1..=3 {
        let f = frame(
            n,
            24.0,
            vec![
                fluid("honey", 101, 0, &mut rng, false),
                fluid("mud", 7, 101, &mut rng, false),
            ],
            vec![object("ball", "ball.obj")],
        );
        writer.submit(f.clone()).unwrap();
        frames.push(f);
    }
    let stats = writer.finish().unwrap();
    assert_eq!(stats.frames, 3);
    assert_eq!(stats.files, 9);

    let mut expected = BTreeSet::new();
    let mut bytes = 0;
    for f in &frames {
        let sim_path = l.sim_path(f.number);
        let text = fs::read_to_string(&sim_path).unwrap();
        bytes += text.len() as u64;
        check_sim(&text, f);
        expected.insert(format!("out/honey.{:04}.sim", f.number));
        for fl in &f.fluids {
            let data = fs::read(l.pdc_path(&fl.name, f.number)).unwrap();
            bytes += data.len() as u64;
            check_pdc(&data, fl);
            expected.insert(format!("out/pdc/{}.{}.pdc", fl.name, 250 * f.number));
        }
    }
    assert_eq!(stats.bytes, bytes);
    assert_eq!(files_under(dir.path()), expected);
}

#[test]
fn frame_writer_surfaces_errors() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    fs::create_dir_all(l.sim_path(2)).unwrap(); // frame 2 cannot be renamed into place
    let writer = FrameWriter::start_with_queue(l.clone(), 0).unwrap();
    let mut rng = Rng(6);
    let mut first_err = None;
    for n in 1..=20 {
        let f = frame(n, 24.0, vec![fluid("honey", 7, 0, &mut rng, false)], vec![]);
        if let Err(e) = writer.submit(f) {
            first_err = Some(e);
            break;
        }
    }
    let e = first_err.expect("submit never reported the failure");
    assert!(e.to_string().starts_with("cannot write frame 2 to "), "{e}");
    let e = writer.finish().unwrap_err();
    assert!(e.to_string().starts_with("cannot write frame 2 to "), "{e}");
    assert!(l.sim_path(1).is_file());
    assert!(!l.sim_path(3).exists());
}

#[test]
fn dropping_a_writer_still_writes_submitted_frames() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(
        dir.path(),
        30.0,
        OutputFormats {
            sim: false,
            pdc: true,
            ..OutputFormats::NONE
        },
    );
    let mut rng = Rng(8);
    {
        let writer = FrameWriter::start(l.clone()).unwrap();
        for n in 0..3 {
            writer
                .submit(frame(
                    n,
                    30.0,
                    vec![fluid("honey", 3, 0, &mut rng, false)],
                    vec![],
                ))
                .unwrap();
        }
    }
    let expected: BTreeSet<String> = [
        "out/pdc/honey.0.pdc",
        "out/pdc/honey.200.pdc",
        "out/pdc/honey.400.pdc",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(files_under(dir.path()), expected);
}

#[test]
fn duplicate_fluid_names_refused() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), 24.0, OutputFormats::default());
    let mut rng = Rng(10);
    let f = frame(
        1,
        24.0,
        vec![
            fluid("honey", 1, 0, &mut rng, false),
            fluid("honey", 1, 1, &mut rng, false),
        ],
        vec![],
    );
    assert!(matches!(
        write_frame_files(&l, &f),
        Err(OutputError::DuplicateFluid { frame: 1, .. })
    ));
    assert!(files_under(dir.path()).is_empty());
}

// ---------------------------------------------------------------- timing (manual)

/// Time to write one frame of 100 000 particles (.sim + .pdc). Prints, asserts nothing
/// about time. Run with:
/// `cargo test --release --test integration -- --ignored --nocapture output_formats::time_100k`
#[test]
#[ignore]
fn time_100k_particle_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(11);
    let f = frame(
        1,
        24.0,
        vec![fluid("honey", 100_000, 0, &mut rng, false)],
        vec![object("ball", "ball.obj")],
    );
    for (label, formats) in [
        (
            "sim only",
            OutputFormats {
                sim: true,
                pdc: false,
                ..OutputFormats::NONE
            },
        ),
        (
            "pdc only",
            OutputFormats {
                sim: false,
                pdc: true,
                ..OutputFormats::NONE
            },
        ),
        ("sim+pdc", OutputFormats::default()),
    ] {
        for sync in [false, true] {
            let l = layout(dir.path(), 24.0, formats).with_sync(sync);
            l.prepare().unwrap();
            write_frame_files(&l, &f).unwrap(); // warm up
            let reps = 10;
            let start = Instant::now();
            for _ in 0..reps {
                write_frame_files(&l, &f).unwrap();
            }
            let per = start.elapsed() / reps;
            eprintln!("{label:9} sync={sync:5}: {per:?} per frame");
        }
    }
    let mut buf = Vec::new();
    let start = Instant::now();
    write_sim(&f, &mut buf).unwrap();
    eprintln!(
        "encode .sim to memory: {:?} ({} bytes)",
        start.elapsed(),
        buf.len()
    );
    let mut buf = Vec::new();
    let start = Instant::now();
    write_pdc(&f.fluids[0], &mut buf).unwrap();
    eprintln!(
        "encode .pdc to memory: {:?} ({} bytes)",
        start.elapsed(),
        buf.len()
    );
}
