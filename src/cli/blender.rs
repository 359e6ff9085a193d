//! `softsub params [--json]` and `softsub blender-addon [--out FILE]`: the scene
//! parameters for tools, and the Blender add-on that matches this binary.
//!
//! The add-on's Python source lives in `src/blender/softsub_blender/` and is embedded
//! here with `include_str!` ([`ADDON_FILES`]), so the zip a binary writes is always the
//! add-on of that binary. The zip holds the package folder `softsub_blender/` (what
//! Blender's Preferences → Add-ons → Install from Disk expects) and `params.json`, the
//! output of `softsub params --json`, from which the add-on builds its property panels
//! (each scene parameter stays declared once, in [`crate::scene::params`]).
//!
//! Entry points: [`params_command`], [`addon_command`], [`write_addon`].

use anyhow::Context;
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `softsub params`'s arguments.
#[derive(Debug, Args)]
pub struct ParamsArgs {
    /// Print the element tree and the parameters as one JSON document (for tools: the
    /// Blender add-on builds its panels from it) instead of Markdown.
    #[arg(long)]
    pub json: bool,
}

/// `softsub blender-addon`'s arguments.
#[derive(Debug, Args)]
pub struct AddonArgs {
    /// The zip to write (Blender: Preferences → Add-ons → Install from Disk).
    #[arg(long, default_value = "softsub_blender.zip")]
    pub out: PathBuf,
}

/// The add-on's folder inside the zip (its Python package name).
pub const PACKAGE: &str = "softsub_blender";

/// The add-on's Python modules: (file name inside [`PACKAGE`], source).
pub const ADDON_FILES: &[(&str, &str)] = &[
    (
        "__init__.py",
        include_str!("../blender/softsub_blender/__init__.py"),
    ),
    (
        "params.py",
        include_str!("../blender/softsub_blender/params.py"),
    ),
    (
        "axes.py",
        include_str!("../blender/softsub_blender/axes.py"),
    ),
    (
        "scene_io.py",
        include_str!("../blender/softsub_blender/scene_io.py"),
    ),
    ("run.py", include_str!("../blender/softsub_blender/run.py")),
    (
        "importer.py",
        include_str!("../blender/softsub_blender/importer.py"),
    ),
    ("ui.py", include_str!("../blender/softsub_blender/ui.py")),
];

/// Prints the parameters: Markdown (tree, then table) or, with `--json`,
/// [`crate::scene::params::json`].
pub fn params_command(args: ParamsArgs) -> anyhow::Result<()> {
    use crate::scene::params;
    if args.json {
        let text = serde_json::to_string_pretty(&params::json())
            .context("encoding the parameters as JSON")?;
        println!("{text}");
    } else {
        print!("{}\n{}", params::markdown_tree(), params::markdown_table());
    }
    Ok(())
}

/// Writes the add-on zip to `args.out` and says where.
pub fn addon_command(args: AddonArgs) -> anyhow::Result<()> {
    let files = write_addon(&args.out)?;
    println!(
        "wrote the softsub Blender add-on ({files} files, softsub {}) to {}; install it in Blender: Edit → Preferences → Add-ons → Install from Disk",
        env!("CARGO_PKG_VERSION"),
        args.out.display()
    );
    Ok(())
}

/// Writes the add-on as a zip at `path` (through a temporary file beside it, renamed
/// when complete); returns how many files it holds.
pub fn write_addon(path: &Path) -> anyhow::Result<usize> {
    let params = serde_json::to_string_pretty(&crate::scene::params::json())
        .context("encoding the parameters as JSON")?;
    let version = format!(
        "{{\"softsub\": \"{}\"}}\n",
        env!("CARGO_PKG_VERSION").replace('"', "")
    );
    let mut entries: Vec<(String, &str)> = ADDON_FILES
        .iter()
        .map(|(name, src)| (format!("{PACKAGE}/{name}"), *src))
        .collect();
    entries.push((format!("{PACKAGE}/params.json"), params.as_str()));
    entries.push((format!("{PACKAGE}/version.json"), version.as_str()));
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "softsub_blender.zip".into()),
        std::process::id()
    ));
    let result = (|| -> anyhow::Result<()> {
        let file = std::fs::File::create(&tmp)?;
        let mut zip = zip::ZipWriter::new(std::io::BufWriter::new(file));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .unix_permissions(0o644);
        for (name, text) in &entries {
            zip.start_file(name.as_str(), options)?;
            zip.write_all(text.as_bytes())?;
        }
        let mut inner = zip.finish()?;
        inner.flush()?;
        inner.get_ref().sync_all()?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e.context(format!("writing the add-on zip {}", path.display())));
    }
    std::fs::rename(&tmp, path).with_context(|| {
        let _ = std::fs::remove_file(&tmp);
        format!("writing the add-on zip {}", path.display())
    })?;
    Ok(entries.len())
}
