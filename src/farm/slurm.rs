//! Slurm job scripts for a wedge: a job array of the simulations, then, for each
//! frame-parallel step the binary has (`render`, `surface`, `export`), a dependent job
//! array split by frame range.
//!
//! Entry point: [`write_scripts`], which writes into `DIR/slurm/`:
//! - `simulate.sbatch`: `--array=0-(N-1)`, one variant per task, `--requeue` and
//!   `--open-mode=append` (a preempted or requeued task resumes from its checkpoint,
//!   since each command has `--resume`; `exec` makes `softsub` the task's process, so
//!   Slurm's SIGTERM reaches it and it stops after the frame in hand);
//! - `<step>.sbatch`: `--array=0-(N×C-1)` for `C` frame ranges per variant, task `i`
//!   running `softsub <step> <run folder of variant i/C> --frames A..B` (range `i%C`);
//! - `submit.sh`: submits the simulations, then each step with
//!   `--dependency=afterok:<simulations> --kill-on-invalid-dep=yes`, and prints the
//!   job ids.

use super::wedge::WedgeError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One job of the manifest.
#[derive(Debug, Clone)]
pub struct Job {
    pub index: usize,
    pub name: String,
    pub values: Vec<(String, String)>,
    pub scene: PathBuf,
    pub out: PathBuf,
    pub command: Vec<String>,
}

/// Writes a file atomically (temporary name in the same folder, then rename).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), WedgeError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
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

fn header(out: &mut String, name: &str, array: usize, logs: &Path, opts: &SlurmOptions) {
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
    steps: &[String],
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
    for step in steps {
        let mut s = String::new();
        let name = format!("{stem}-{step}");
        header(&mut s, &name, jobs.len() * chunks.len(), &logs, opts);
        let runs: Vec<String> = jobs
            .iter()
            .map(|j| shell_quote(&j.out.to_string_lossy()))
            .collect();
        let _ = writeln!(s, "runs=({})", runs.join(" "));
        let firsts: Vec<String> = chunks.iter().map(|c| c.0.to_string()).collect();
        let lasts: Vec<String> = chunks.iter().map(|c| c.1.to_string()).collect();
        let _ = writeln!(s, "firsts=({})", firsts.join(" "));
        let _ = writeln!(s, "lasts=({})", lasts.join(" "));
        let _ = writeln!(
            s,
            "i=${{SLURM_ARRAY_TASK_ID:?not a job array task}}\nv=$((i / {n}))\nc=$((i % {n}))",
            n = chunks.len()
        );
        let _ = writeln!(
            s,
            "exec {exe} {} \"${{runs[$v]}}\" --frames \"${{firsts[$c]}}..${{lasts[$c]}}\"",
            shell_quote(step)
        );
        let file = format!("{step}.sbatch");
        write_executable(&slurm.join(&file), &s)?;
        let _ = writeln!(
            submit,
            "{v}=$(sbatch --parsable --dependency=afterok:\"$sim\" --kill-on-invalid-dep=yes {file})\necho \"{n} ${v}\"",
            v = step.replace('-', "_"),
            n = step,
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
}
