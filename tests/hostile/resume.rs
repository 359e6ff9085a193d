//! Hostile inputs to the resume path (and the run's messages).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn softsub() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

/// Runs `c` to its end, or kills it after a minute and fails (a run that blocks on a
/// FIFO would otherwise hang the tests).
fn finish(mut c: Command) -> Output {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("softsub hung; stderr: {}", text(&o.stderr));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

const FAR_TOO_SLOW: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="slow" FramesPerSecond="1e-9" Frames="5" Substeps="4">
  <Environment Width="10" Height="10" Depth="10"/>
  <Fluid Name="goo" ParticleSize="1">
    <Box Min="-1 1 -1" Max="0 2 0" Spacing="1"/>
  </Fluid>
</Scene>
"#;

/// misc-messages, FramesPerSecond="1e-9": no substep count the advice could name is
/// stable, so the advice names the frame rate instead of `--substeps 1000000` (which,
/// followed, gave the same advice again).
#[test]
fn a_frame_too_long_for_any_substep_count_blames_the_frame_rate() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "slow.scene", FAR_TOO_SLOW);
    let out = dir.path().join("out");
    for substeps in ["4", "1000000"] {
        let mut c = softsub();
        c.arg("run")
            .arg(&scene)
            .args([
                "--backend",
                "cpu",
                "--frames",
                "1",
                "--substeps",
                substeps,
                "--out",
            ])
            .arg(&out)
            .arg("--overwrite");
        let o = finish(c);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("diverged"), "{err}");
        assert!(
            err.contains("no substep count fixes it")
                && err.contains("FramesPerSecond=0.000000001")
                && err.contains("raise the scene's FramesPerSecond"),
            "{err}"
        );
        assert!(!err.contains("--substeps 1000000`"), "{err}");
    }
    let mut c = softsub();
    c.arg("check").arg(&scene).args(["--backend", "cpu"]);
    let o = finish(c);
    let said = text(&o.stdout);
    assert!(
        said.contains("no substep count fixes it") && !said.contains("use at least --substeps"),
        "{said}"
    );
}
