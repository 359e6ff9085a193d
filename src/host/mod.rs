//! What the host machine takes: writing a file the user named
//! ([`files::write_user_file`]: atomic for a regular file, through a device or FIFO,
//! never replacing a symlink or a device node). A leaf: it uses nothing else of the
//! crate.

pub mod files;
