//! TEMP
use super::camera::CameraOverrides;
use super::command::RenderArgs;
pub fn render_recorded_dir(
    _args: &RenderArgs,
    _w: u32,
    _h: u32,
    _o: CameraOverrides,
    _m: &indicatif::MultiProgress,
    _q: bool,
) -> anyhow::Result<()> {
    anyhow::bail!("todo")
}
