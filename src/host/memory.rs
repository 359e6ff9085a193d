//! The memory this process may still allocate: the least of what the machine has
//! available (`/proc/meminfo`'s `MemAvailable`), what the address-space limit leaves
//! (`RLIMIT_AS`, set by `ulimit -v` or `prlimit --as`, less the address space already
//! in use), and what the process's memory cgroup leaves (cgroup v2 `memory.max` or v1
//! `memory.limit_in_bytes`, on the process's own cgroup from `/proc/self/cgroup` and its
//! ancestors, less what the cgroup uses apart from reclaimable file cache; how Slurm and
//! containers limit a job).
//!
//! Entry point: [`memory_limit`]. The file parsers are separate functions so that they
//! can be tested on given text.

use std::path::{Path, PathBuf};

/// What bounds the memory a process may still allocate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LimitSource {
    /// `/proc/meminfo`'s `MemAvailable`.
    Available,
    /// `RLIMIT_AS`: the limit, and the address space already in use (bytes).
    AddressSpace { limit: u64, used: u64 },
    /// A memory cgroup's limit: its file, the limit, and its use (bytes).
    Cgroup {
        file: PathBuf,
        limit: u64,
        used: u64,
    },
}

/// The memory a process may still allocate (bytes) and what sets it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MemoryLimit {
    pub bytes: u64,
    pub source: LimitSource,
}

impl std::fmt::Display for MemoryLimit {
    /// `the memory this machine has available (MemAvailable)`, `what the address-space
    /// limit (RLIMIT_AS, ulimit -v / prlimit --as) of 4.0 GB leaves, 0.1 GB being in use`, ...
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let gb = |b: u64| format!("{:.1} GB", b as f64 / 1e9);
        match &self.source {
            LimitSource::Available => {
                write!(f, "the memory this machine has available (MemAvailable)")
            }
            LimitSource::AddressSpace { limit, used } => write!(
                f,
                "what the address-space limit (RLIMIT_AS: ulimit -v, prlimit --as) of {} leaves, {} being in use",
                gb(*limit),
                gb(*used)
            ),
            LimitSource::Cgroup { file, limit, used } => write!(
                f,
                "what the memory cgroup's limit ({}: {}) leaves, {} being in use",
                file.display(),
                gb(*limit),
                gb(*used)
            ),
        }
    }
}

/// The least of the limits of this module's header that apply; `None` when none can be
/// read (not Linux).
pub fn memory_limit() -> Option<MemoryLimit> {
    let mut all = Vec::new();
    if let Some(bytes) = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| meminfo_field(&t, "MemAvailable:"))
    {
        all.push(MemoryLimit {
            bytes,
            source: LimitSource::Available,
        });
    }
    all.extend(address_space());
    all.extend(cgroup());
    all.into_iter().min_by_key(|l| l.bytes)
}

/// A `kB` field of `/proc/meminfo` or `/proc/self/status` text, in bytes.
pub fn meminfo_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

/// What `RLIMIT_AS` leaves: its soft limit less `VmSize`, the address space in use.
fn address_space() -> Option<MemoryLimit> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit only writes the struct it is given.
    if unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut r) } != 0 || r.rlim_cur == libc::RLIM_INFINITY
    {
        return None;
    }
    let limit = r.rlim_cur;
    let used = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| meminfo_field(&t, "VmSize:"))
        .unwrap_or(0);
    Some(MemoryLimit {
        bytes: limit.saturating_sub(used),
        source: LimitSource::AddressSpace { limit, used },
    })
}

/// A limit that is no limit: v2 writes `max`, v1 a number near `i64::MAX`.
const UNLIMITED: u64 = 1 << 60;

/// The cgroup paths of `/proc/self/cgroup` text: the v2 path (`0::/a/b`) and the v1
/// memory controller's (`4:memory:/a/b`).
pub fn cgroup_paths(text: &str) -> (Option<String>, Option<String>) {
    let mut v2 = None;
    let mut v1 = None;
    for line in text.lines() {
        let mut parts = line.splitn(3, ':');
        let (Some(id), Some(controllers), Some(path)) = (parts.next(), parts.next(), parts.next())
        else {
            continue;
        };
        if id == "0" && controllers.is_empty() {
            v2 = Some(path.to_string());
        } else if controllers.split(',').any(|c| c == "memory") {
            v1 = Some(path.to_string());
        }
    }
    (v2, v1)
}

/// A limit file's value: `None` for `max` or an unlimited number.
pub fn limit_value(text: &str) -> Option<u64> {
    let v: u64 = text.trim().parse().ok()?;
    (v < UNLIMITED).then_some(v)
}

/// A `memory.stat` field (bytes).
pub fn stat_field(text: &str, name: &str) -> Option<u64> {
    text.lines().find_map(|l| {
        let mut w = l.split_whitespace();
        (w.next() == Some(name)).then(|| w.next()?.parse().ok())?
    })
}

/// The folders of cgroup `path` under `mount`, itself first then each ancestor; when
/// the path is not there (a container's own namespace mounts its cgroup at the root),
/// the root alone.
fn cgroup_dirs(mount: &Path, path: &str) -> Vec<PathBuf> {
    let own = mount.join(path.trim_start_matches('/'));
    if !own.is_dir() {
        return vec![mount.to_path_buf()];
    }
    own.ancestors()
        .take_while(|d| d.starts_with(mount))
        .map(Path::to_path_buf)
        .collect()
}

/// The tightest memory cgroup limit on this process, less what each cgroup uses apart
/// from its file cache.
fn cgroup() -> Option<MemoryLimit> {
    let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let (v2, v1) = cgroup_paths(&text);
    let read = |p: &Path| std::fs::read_to_string(p).ok();
    let mut best: Option<MemoryLimit> = None;
    let mut consider = |file: PathBuf, usage: PathBuf, stat: PathBuf, cache: &str| {
        let Some(limit) = read(&file).as_deref().and_then(limit_value) else {
            return;
        };
        let current = read(&usage)
            .and_then(|t| t.trim().parse::<u64>().ok())
            .unwrap_or(0);
        let cached = read(&stat)
            .as_deref()
            .and_then(|t| stat_field(t, cache))
            .unwrap_or(0);
        let used = current.saturating_sub(cached);
        let l = MemoryLimit {
            bytes: limit.saturating_sub(used),
            source: LimitSource::Cgroup { file, limit, used },
        };
        if best.as_ref().is_none_or(|b| l.bytes < b.bytes) {
            best = Some(l);
        }
    };
    if let Some(path) = v2 {
        let mount = Path::new("/sys/fs/cgroup");
        for dir in cgroup_dirs(mount, &path) {
            consider(
                dir.join("memory.max"),
                dir.join("memory.current"),
                dir.join("memory.stat"),
                "file",
            );
        }
    }
    if let Some(path) = v1 {
        let mount = Path::new("/sys/fs/cgroup/memory");
        for dir in cgroup_dirs(mount, &path) {
            consider(
                dir.join("memory.limit_in_bytes"),
                dir.join("memory.usage_in_bytes"),
                dir.join("memory.stat"),
                "total_cache",
            );
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cgroup_files_parse() {
        let v1 = "9:name=systemd:/\n4:memory:/slurm/uid_1/job_7\n0::/\n";
        assert_eq!(
            cgroup_paths(v1),
            (Some("/".into()), Some("/slurm/uid_1/job_7".into()))
        );
        let v2 = "0::/system.slice/job.scope\n";
        assert_eq!(
            cgroup_paths(v2),
            (Some("/system.slice/job.scope".into()), None)
        );
        assert_eq!(cgroup_paths("3:cpu,memory:/x\n").1, Some("/x".into()));
        assert_eq!(limit_value("max\n"), None);
        assert_eq!(limit_value("9223372036854771712\n"), None);
        assert_eq!(limit_value("4000000000\n"), Some(4_000_000_000));
        assert_eq!(stat_field("anon 10\nfile 2048\n", "file"), Some(2048));
        assert_eq!(stat_field("anon 10\n", "file"), None);
        assert_eq!(
            meminfo_field("MemTotal: 10 kB\nMemAvailable:   3 kB\n", "MemAvailable:"),
            Some(3072)
        );
    }

    #[test]
    fn the_limit_is_the_least_and_says_what_sets_it() {
        let l = memory_limit().expect("Linux has /proc/meminfo");
        assert!(l.bytes > 0);
        let text = l.to_string();
        assert!(
            text.contains("MemAvailable") || text.contains("RLIMIT_AS") || text.contains("cgroup"),
            "{text}"
        );
    }
}
