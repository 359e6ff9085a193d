//! TODO
use super::SceneDesc;
/// TODO
#[derive(Debug, thiserror::Error)]
#[error("todo")]
pub struct SceneError;
/// TODO
pub fn load_scene(_p: &std::path::Path) -> Result<SceneDesc, SceneError> {
    Err(SceneError)
}
/// TODO
pub fn parse_scene_str(_s: &str, _p: &std::path::Path) -> Result<SceneDesc, SceneError> {
    Err(SceneError)
}
