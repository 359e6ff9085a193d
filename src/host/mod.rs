//! What the host machine allows and how to write to it: the memory this process may
//! still use ([`memory::memory_limit`]: `MemAvailable`, `RLIMIT_AS`, the cgroup's
//! limit, whichever is least), and writing a file the user named
//! ([`files::write_user_file`]: atomic for a regular file, through a device or FIFO,
//! never replacing a symlink or a device node). A leaf: it uses nothing else of the
//! crate.

pub mod files;
pub mod memory;
