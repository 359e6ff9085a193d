//! Slurm job scripts for a wedge: a job array of the simulations, then, for each
//! step after them that the binary has (`render`, `surface`, `export`,
//! [`super::steps::FrameStep`]), a dependent job array: split by frame range
//! (render, surface), or one task per variant (export, which takes the run folder's
//! lock and writes the whole run's USD stage and `.pvd`).
//!
//! Entry point: [`write_scripts`], which writes into `DIR/slurm/`:
//! - `simulate.sbatch`: `--array=0-(N-1)`, one variant per task, `--requeue` and
//!   `--open-mode=append` (a preempted or requeued task resumes from its checkpoint,
//!   since each command has `--resume`; `exec` makes `softsub` the task's process, so
//!   Slurm's SIGTERM reaches it and it stops after the frame in hand);
//! - `<step>.sbatch` by frame range: `--array=0-(N×C-1)` for `C` frame ranges per
//!   variant, task `i` running the step on variant `i/C` (its run folder and `--scene`,
//!   render into `renders/<name>/`) for range `i%C`;
//! - `export.sbatch`: `--array=0-(N-1)`, task `i` exporting variant `i`'s frames;
//! - `submit.sh`: submits the simulations, then each step with
//!   `--dependency=afterok:<simulations> --kill-on-invalid-dep=yes` (an export that
//!   writes surfaces also after the surface step, so the two never write the same
//!   meshes at once), and prints the job ids.

use super::steps::{FrameStep, Job, StepArg};
use super::wedge::WedgeError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes a file atomically (temporary name in the same folder, then rename).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), WedgeError> {
    let tmp = crate::host::files::temp_path(path);
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io(path)(e)
        })
}

/// An I/O error on `path`.
pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WedgeError + '_ {
    move |source| WedgeError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Options of the Slurm scripts.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// `--partition`, if any.
    pub partition: Option<String>,
    /// CPUs per task (`--cpus-per-task`, and `RAYON_NUM_THREADS`: a requeued task uses
    /// the same thread count, so its frames stay byte-identical).
    pub cpus: u32,
    /// `--time` limit, if any (Slurm's syntax, e.g. `2:00:00`).
    pub time: Option<String>,
}

/// Checks what goes into the scripts' `#SBATCH` lines before anything is written: Slurm
/// reads them as words up to the end of the line, unquoted, so a space, a quote or a
/// newline in `--partition`, `--time` or the `--out` path (the logs' folder) would cut
/// an option short or add a line of the user's own.
///
/// Errors: [`WedgeError::SlurmValue`] naming the value and the rule.
pub fn check_options(out: &Path, opts: &SlurmOptions) -> Result<(), WedgeError> {
    let word = |what, value: &str, ok: fn(char) -> bool, rule| {
        if value.is_empty() || !value.chars().all(ok) {
            return Err(WedgeError::SlurmValue {
                what,
                value: value.chars().take(200).collect(),
                rule,
            });
        }
        Ok(())
    };
    if let Some(p) = &opts.partition {
        word(
            "--partition",
            p,
            |c| c.is_ascii_alphanumeric() || "_.,-".contains(c),
            "a Slurm partition name (letters, digits, `_ . , -`)",
        )?;
    }
    if let Some(t) = &opts.time {
        word(
            "--time",
            t,
            |c| c.is_ascii_alphanumeric() || ":-".contains(c),
            "a Slurm time limit such as `2:00:00` or `1-12:00:00`",
        )?;
    }
    let out = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    word(
        "--out",
        &out.to_string_lossy(),
        |c| !(c.is_whitespace() || c.is_control() || "'\"%\\".contains(c)),
        "the #SBATCH --output line names a folder in it, so with --slurm the path may hold no space, quote, `%`, backslash or control character",
    )
}

/// `name` as a Slurm job name: letters, digits and `- _ .` (anything else `_`).
fn job_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn header(out: &mut String, name: &str, array: usize, logs: &Path, opts: &SlurmOptions) {
    let name = job_name(name);
    let _ = writeln!(out, "#!/bin/bash");
    let _ = writeln!(out, "#SBATCH --job-name={name}");
    let _ = writeln!(out, "#SBATCH --array=0-{}", array.saturating_sub(1));
    let _ = writeln!(
        out,
        "#SBATCH --output={}/{name}-%A_%a.out",
        logs.to_string_lossy()
    );
    let _ = writeln!(out, "#SBATCH --open-mode=append");
    let _ = writeln!(out, "#SBATCH --requeue");
    let _ = writeln!(out, "#SBATCH --cpus-per-task={}", opts.cpus.max(1));
    if let Some(p) = &opts.partition {
        let _ = writeln!(out, "#SBATCH --partition={p}");
    }
    if let Some(t) = &opts.time {
        let _ = writeln!(out, "#SBATCH --time={t}");
    }
    let _ = writeln!(out, "# Written by softsub wedge.");
    let _ = writeln!(out, "export RAYON_NUM_THREADS={}", opts.cpus.max(1));
}

/// Writes the scripts (module docs); returns the path of `submit.sh`.
pub fn write_scripts(
    dir: &Path,
    jobs: &[Job],
    exe: &Path,
    steps: &[FrameStep],
    chunks: &[(u32, u32)],
    opts: &SlurmOptions,
) -> Result<PathBuf, WedgeError> {
    let slurm = dir.join("slurm");
    let logs = slurm.join("logs");
    std::fs::create_dir_all(&logs).map_err(|source| WedgeError::Io {
        path: logs.clone(),
        source,
    })?;
    let stem = jobs
        .first()
        .map(|j| j.name.rsplit_once('_').map_or(j.name.as_str(), |(s, _)| s))
        .unwrap_or("wedge")
        .to_string();
    let mut sim = String::new();
    header(&mut sim, &format!("{stem}-sim"), jobs.len(), &logs, opts);
    let _ = writeln!(
        sim,
        "case \"${{SLURM_ARRAY_TASK_ID:?not a job array task}}\" in"
    );
    for j in jobs {
        let cmd: Vec<String> = j.command.iter().map(|a| shell_quote(a)).collect();
        let _ = writeln!(sim, "  {}) exec {} ;;", j.index, cmd.join(" "));
    }
    let _ = writeln!(
        sim,
        "  *) echo \"no variant $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac"
    );
    write_executable(&slurm.join("simulate.sbatch"), &sim)?;

    let mut submit = String::from(
        "#!/bin/bash\n# Written by softsub wedge: submits the simulations, then the frame steps.\nset -euo pipefail\ncd \"$(dirname \"$0\")\"\nsim=$(sbatch --parsable simulate.sbatch)\necho \"simulate $sim\"\n",
    );
    let exe = shell_quote(&exe.to_string_lossy());
    let array = |f: &dyn Fn(&Job) -> &Path| {
        jobs.iter()
            .map(|j| shell_quote(&f(j).to_string_lossy()))
            .collect::<Vec<_>>()
            .join(" ")
    };
    // Export last: it may wait for the surface step.
    let mut ordered = steps.to_vec();
    ordered.sort_by_key(|s| matches!(s, FrameStep::Export(_)));
    for step in &ordered {
        let name = step.name();
        let per = if step.by_range() { chunks.len() } else { 1 };
        let mut s = String::new();
        header(
            &mut s,
            &format!("{stem}-{name}"),
            jobs.len() * per,
            &logs,
            opts,
        );
        let _ = writeln!(s, "runs=({})", array(&|j| &j.out));
        let _ = writeln!(s, "scenes=({})", array(&|j| &j.scene));
        let args = step.args();
        if args.contains(&StepArg::RenderOut) {
            let _ = writeln!(s, "renders=({})", array(&|j| &j.render));
        }
        if step.by_range() {
            let firsts: Vec<String> = chunks.iter().map(|c| c.0.to_string()).collect();
            let lasts: Vec<String> = chunks.iter().map(|c| c.1.to_string()).collect();
            let _ = writeln!(s, "firsts=({})", firsts.join(" "));
            let _ = writeln!(s, "lasts=({})", lasts.join(" "));
        }
        let _ = writeln!(
            s,
            "i=${{SLURM_ARRAY_TASK_ID:?not a job array task}}\nv=$((i / {per}))\nc=$((i % {per}))"
        );
        let _ = writeln!(
            s,
            "if [ \"$v\" -ge {} ]; then echo \"no task $i\" >&2; exit 2; fi",
            jobs.len()
        );
        let words: Vec<String> = args
            .iter()
            .map(|a| match a {
                StepArg::Lit(l) => shell_quote(l),
                StepArg::Run => "\"${runs[$v]}\"".into(),
                StepArg::Scene => "\"${scenes[$v]}\"".into(),
                StepArg::RenderOut => "\"${renders[$v]}\"".into(),
                StepArg::Frames => "\"${firsts[$c]}..${lasts[$c]}\"".into(),
            })
            .collect();
        let _ = writeln!(s, "exec {exe} {}", words.join(" "));
        let file = format!("{name}.sbatch");
        write_executable(&slurm.join(&file), &s)?;
        let mut after = "\"$sim\"".to_string();
        if matches!(step, FrameStep::Export(f) if f.surface) && steps.contains(&FrameStep::Surface)
        {
            after.push_str(":\"$job_surface\"");
        }
        let _ = writeln!(
            submit,
            "job_{name}=$(sbatch --parsable --dependency=afterok:{after} --kill-on-invalid-dep=yes {file})\necho \"{name} $job_{name}\"",
        );
    }
    let path = slurm.join("submit.sh");
    write_executable(&path, &submit)?;
    Ok(path)
}

fn write_executable(path: &Path, text: &str) -> Result<(), WedgeError> {
    write_file(path, text.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).map_err(
            |source| WedgeError::Io {
                path: path.to_path_buf(),
                source,
            },
        )?;
    }
    Ok(())
}

/// `a` as one POSIX shell word (single-quoted unless it is plainly safe).
pub fn shell_quote(a: &str) -> String {
    let plain = !a.is_empty()
        && a.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_./=:,@%+".contains(&b));
    if plain {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting() {
        assert_eq!(shell_quote("scenes/quick.scene"), "scenes/quick.scene");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn sbatch_lines_take_only_plain_words() {
        let opts = |partition: Option<&str>, time: Option<&str>| SlurmOptions {
            partition: partition.map(String::from),
            cpus: 1,
            time: time.map(String::from),
        };
        assert!(
            check_options(
                Path::new("/tmp/w"),
                &opts(Some("gpu-a100"), Some("1-12:00:00"))
            )
            .is_ok()
        );
        for (out, o) in [
            ("/tmp/w", opts(Some("a\n#SBATCH --x"), None)),
            ("/tmp/w", opts(None, Some("2:00 x"))),
            ("/tmp/with space", opts(None, None)),
            ("/tmp/50%", opts(None, None)),
        ] {
            let e = check_options(Path::new(out), &o).unwrap_err();
            assert!(matches!(e, WedgeError::SlurmValue { .. }), "{e}");
        }
        assert_eq!(job_name("my scene\n#SBATCH"), "my_scene__SBATCH");
    }
}
