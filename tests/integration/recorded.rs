//! Reading a recorded run back (`softsub::recorded`): the `.sim` and `.pdc` readers are
//! the exact inverses of the writers, a run's folder is found with its scene, frame
//! ranges select exactly the frames asked for, and bad folders get clear errors.

use std::path::Path;
use std::process::Command;

use softsub::output::frame::{FluidFrame, FrameRecord, ObjectFrame};
use softsub::output::{pdc, sim};
use softsub::recorded::{FrameRange, RecordedError, RecordedRun};

fn frame(number: u32) -> FrameRecord {
    let n = 37 + number as usize;
    let fluid = |name: &str, first_id: u32, n: usize, s: f32| FluidFrame {
        name: name.into(),
        positions: (0..n)
            .map(|k| [k as f32 * 0.1 + s, -(k as f32) / 3.0, 1e-7 * k as f32])
            .collect(),
        velocities: Vec::new(),
        first_id,
        ids: Vec::new(),
    };
    FrameRecord {
        number,
        time: f64::from(number) / 24.0,
        fluids: vec![
            fluid("honey", 0, n, 0.5),
            fluid("oil & <water>", n as u32, 5, -2.0),
        ],
        objects: vec![ObjectFrame {
            name: "ball".into(),
            uniform_scale: 1.5,
            position: [0.1, 2.0 / 3.0, -4.0],
            rotation: [0.0, 0.5f64.sqrt(), 0.0, 0.5f64.sqrt()],
            filename: "testGeo/ball.obj".into(),
        }],
    }
}

#[test]
fn sim_reader_inverts_the_writer() {
    for number in [0u32, 1, 17] {
        let f = frame(number);
        let mut bytes = Vec::new();
        sim::write_sim(&f, &mut bytes).expect("write");
        let text = String::from_utf8(bytes).expect("utf-8");
        let back = sim::read_sim(&text).expect("read");
        assert_eq!(back, f, "frame {number} did not round-trip:\n{text}");
    }
}

#[test]
fn sim_reader_refuses_damage() {
    let mut bytes = Vec::new();
    sim::write_sim(&frame(3), &mut bytes).expect("write");
    let text = String::from_utf8(bytes).expect("utf-8");
    let cases = [
        (
            text.replacen("ParticleNumber=\"40\"", "ParticleNumber=\"41\"", 1),
            "41",
        ),
        (text.replacen("Time=", "Tim=", 1), "Time"),
        (text.replacen("0.5 ", "nan ", 1), "nan"),
        (text[..text.len() / 2].to_string(), ""),
    ];
    for (bad, needle) in cases {
        match sim::read_sim(&bad) {
            Ok(f) if needle.is_empty() && f.fluids.len() < 2 => {} // truncated: no full fluid
            Ok(f) => panic!("damaged .sim accepted ({needle}): {f:?}"),
            Err(e) => assert!(e.to_string().contains(needle), "{e} should name {needle}"),
        }
    }
}

#[test]
fn pdc_reader_inverts_the_writer() {
    for n in [0usize, 1, 255, 1000] {
        let f = FluidFrame {
            name: "honey".into(),
            positions: (0..n).map(|k| [k as f32, 0.25, -1e-3 * k as f32]).collect(),
            velocities: (0..n).map(|k| [-(k as f32), 7.5, 1e3]).collect(),
            first_id: 11,
            ids: Vec::new(),
        };
        let mut bytes = Vec::new();
        pdc::write_pdc(&f, &mut bytes).expect("write");
        let back = pdc::read_pdc(&bytes).expect("read");
        assert_eq!(back.positions, f.positions);
        assert_eq!(back.velocities, f.velocities);
        assert_eq!(back.ids, (11..11 + n as u32).collect::<Vec<_>>());
        // every truncation is refused, never a panic or a short read taken as whole
        for cut in [0, 3, 20, bytes.len() / 2, bytes.len().saturating_sub(1)] {
            if cut < bytes.len() {
                assert!(pdc::read_pdc(&bytes[..cut]).is_err(), "n {n}, cut at {cut}");
            }
        }
    }
}

#[test]
fn frame_ranges_parse() {
    let r = |s: &str| s.parse::<FrameRange>();
    assert_eq!(r("0..49"), Ok(FrameRange { first: 0, last: 49 }));
    assert_eq!(r("7"), Ok(FrameRange { first: 7, last: 7 }));
    assert_eq!(r("3..=5"), Ok(FrameRange { first: 3, last: 5 }));
    for bad in ["", "a..3", "5..2", "1..", "-1..4", "1.5"] {
        let e = r(bad).expect_err(bad);
        assert!(e.contains(bad) || bad.is_empty(), "{e}");
    }
}

fn run_quick(dir: &Path, frames: u32) {
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quick.scene"),
        dir.join("quick.scene"),
    )
    .expect("copy scene");
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "quick.scene", "--backend", "cpu", "-q", "--frames"])
        .arg(frames.to_string())
        .current_dir(dir)
        .output()
        .expect("run softsub");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_run_reads_back_with_its_scene() {
    let tmp = tempfile::tempdir().expect("temp dir");
    run_quick(tmp.path(), 4);
    let sim_dir = tmp.path().join("quickSim");
    let run = RecordedRun::open(&sim_dir, None).expect("open the Sim folder");
    assert_eq!(run.frames, vec![0, 1, 2, 3, 4]);
    assert_eq!(run.scene.name, "quick");
    let by_scene = RecordedRun::open(&tmp.path().join("quick.scene"), None).expect("open");
    assert_eq!(by_scene.frames, run.frames);

    let f0 = run.read_frame(0).expect("frame 0");
    // frame 0 is the scene's initial state
    let initial: Vec<[f32; 3]> = run.scene.fluids[0]
        .positions
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    assert_eq!(f0.fluids[0].positions, initial);
    let f4 = run.read_frame(4).expect("frame 4");
    assert_eq!(f4.number, 4);
    assert!((f4.time - 4.0 / 24.0).abs() < 1e-12);
    for f in &f4.fluids {
        assert_eq!(
            f.velocities.len(),
            f.positions.len(),
            "velocities from the .pdc"
        );
        assert!(
            f.velocities.iter().any(|v| v[1] != 0.0),
            "moving under gravity"
        );
    }
    assert_ne!(f4.fluids[0].positions, f0.fluids[0].positions);

    assert_eq!(run.select(None).expect("all"), vec![0, 1, 2, 3, 4]);
    let a = run
        .select(Some("0..1".parse().expect("range")))
        .expect("0..1");
    let b = run
        .select(Some("2..4".parse().expect("range")))
        .expect("2..4");
    assert_eq!([a, b].concat(), run.frames, "split ranges cover the whole");
    let past = run
        .select(Some("3..5".parse().expect("range")))
        .expect_err("past the end");
    assert!(past.to_string().contains("last recorded frame"), "{past}");

    // a missing frame inside a range is named
    std::fs::remove_file(sim_dir.join("quick.0002.sim")).expect("remove");
    let run = RecordedRun::open(&sim_dir, None).expect("reopen");
    let gap = run
        .select(Some("1..3".parse().expect("range")))
        .expect_err("gap");
    assert!(
        gap.to_string().contains("frames 2 are not recorded"),
        "{gap}"
    );

    // a damaged cache is refused, naming the file
    let pdc_file = sim_dir.join("pdc/honey.250.pdc");
    let bytes = std::fs::read(&pdc_file).expect("read pdc");
    std::fs::write(&pdc_file, &bytes[..bytes.len() - 9]).expect("truncate");
    let e = run.read_frame(1).expect_err("damaged pdc");
    assert!(e.to_string().contains("honey.250.pdc"), "{e}");
}

#[test]
fn folders_without_frames_or_scene_are_refused() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let empty = tmp.path().join("emptySim");
    std::fs::create_dir(&empty).expect("mkdir");
    let e = RecordedRun::open(&empty, None).expect_err("no frames");
    assert!(matches!(e, RecordedError::NoFrames { .. }), "{e}");

    run_quick(tmp.path(), 1);
    let moved = tmp.path().join("elsewhere/quickSim");
    std::fs::create_dir_all(moved.parent().expect("parent")).expect("mkdir");
    std::fs::rename(tmp.path().join("quickSim"), &moved).expect("move");
    let e = RecordedRun::open(&moved, None).expect_err("no scene beside it");
    assert!(e.to_string().contains("--scene"), "{e}");
    let ok = RecordedRun::open(&moved, Some(&tmp.path().join("quick.scene"))).expect("--scene");
    assert_eq!(ok.frames, vec![0, 1]);

    std::fs::write(
        moved.join("other.0000.sim"),
        "<Frame Number=\"0\" Time=\"0\"/>",
    )
    .expect("write");
    let e = RecordedRun::open(&moved, None).expect_err("two scenes");
    assert!(e.to_string().contains("other, quick"), "{e}");
}
