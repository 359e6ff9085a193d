//! The names a scene declares (layer 0, a leaf): where each fluid or object was declared,
//! for the rules that look names up (pairs, sinks, fields).

/// Where a fluid or object name was declared.
pub(super) struct Entity {
    pub(super) is_fluid: bool,
    pub(super) index: usize,
    pub(super) line: u32,
}
