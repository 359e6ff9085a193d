//! What the hostile-input modules share: the reproducers' tiny scene and running the
//! real binary with a time limit (a command that blocks on a FIFO, or draws for hours
//! where it should refuse, must fail its test, not hang the suite).

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The reproducers' scene: 8 particles of `goo`, 5 frames at 24 fps (ticks of 250).
pub const TINY: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="tiny" FramesPerSecond="24" Frames="5" Substeps="4">
  <Environment Width="10" Height="10" Depth="10"/>
  <Fluid Name="goo" ParticleSize="1">
    <Box Min="-1 1 -1" Max="0 2 0" Spacing="1"/>
  </Fluid>
</Scene>
"#;

/// `softsub ARGS` in `dir`, within 300 s ([`softsub_within`]).
pub fn softsub(dir: &Path, args: &[&str]) -> Output {
    softsub_within(dir, args, 300)
}

/// `softsub ARGS` in `dir` (no Wayland display, so a window goes to X11 or nowhere),
/// killed and the test failed if it has not finished after `secs` seconds.
pub fn softsub_within(dir: &Path, args: &[&str], secs: u64) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .current_dir(dir)
        .args(args)
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start softsub");
    let start = Instant::now();
    while child.try_wait().expect("wait for softsub").is_none() {
        if start.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            let o = child.wait_with_output().expect("softsub's output");
            panic!("softsub {args:?} did not finish in {secs} s:\n{}", text(&o));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("softsub's output")
}

/// A command's exit status, stdout and stderr, for failure messages.
pub fn text(o: &Output) -> String {
    format!(
        "rc {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
