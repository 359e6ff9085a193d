//! Little-endian byte encoding of a solver's state, for checkpoints
//! ([`crate::backend::solver::Solver::save_state`] / `restore_state`).
//!
//! Entry points: [`StateWriter`] and [`StateReader`]. Every read is bounds-checked: a short
//! or inconsistent blob is an error naming what was being read, never a panic.
//! [`writer_of`] names the backend (and device) that wrote a state, from its first field:
//! the CPU backend's precision (`f32`, `f64`) or [`GPU_TAG`] followed by the device.

/// The first field of a state the GPU backend writes (the CPU backend writes its
/// precision there).
pub const GPU_TAG: &str = "gpu";

/// Who wrote the solver state `state`, for messages: `the GPU backend on <device>`,
/// `the CPU backend at f32 precision`.
pub fn writer_of(state: &[u8]) -> String {
    let mut r = StateReader::new(state);
    match r.str("the backend").as_deref() {
        Ok(GPU_TAG) => match r.str("the device") {
            Ok(device) => format!("the GPU backend on {device}"),
            Err(_) => "the GPU backend".into(),
        },
        Ok(p @ ("f32" | "f64")) => format!("the CPU backend at {p} precision"),
        Ok(other) => format!("an unknown backend (`{other}`)"),
        Err(_) => "an unreadable solver state".into(),
    }
}

/// Appends values to a byte vector.
#[derive(Debug, Default)]
pub struct StateWriter {
    pub bytes: Vec<u8>,
}

impl StateWriter {
    pub fn u32(&mut self, x: u32) {
        self.bytes.extend_from_slice(&x.to_le_bytes());
    }
    pub fn u64(&mut self, x: u64) {
        self.bytes.extend_from_slice(&x.to_le_bytes());
    }
    pub fn f64(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    pub fn f32(&mut self, x: f32) {
        self.u32(x.to_bits());
    }
    pub fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.bytes.extend_from_slice(s.as_bytes());
    }
}

/// Reads values back in the order a [`StateWriter`] wrote them.
#[derive(Debug)]
pub struct StateReader<'a> {
    rest: &'a [u8],
}

impl<'a> StateReader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        StateReader { rest: bytes }
    }
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if self.rest.len() < n {
            return Err(format!("the solver state ends inside {what}"));
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Ok(head)
    }
    pub fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    pub fn byte(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }
    pub fn bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        self.take(n, what)
    }
    pub fn f64(&mut self, what: &str) -> Result<f64, String> {
        self.u64(what).map(f64::from_bits)
    }
    pub fn f32(&mut self, what: &str) -> Result<f32, String> {
        self.u32(what).map(f32::from_bits)
    }
    pub fn str(&mut self, what: &str) -> Result<String, String> {
        let n = self.u64(what)?;
        let n = usize::try_from(n).map_err(|_| format!("{what}: length {n} too large"))?;
        let b = self.take(n, what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8"))
    }
    /// Fails unless every byte was read.
    pub fn finish(self) -> Result<(), String> {
        if self.rest.is_empty() {
            Ok(())
        } else {
            Err(format!(
                "{} unexpected bytes after the solver state",
                self.rest.len()
            ))
        }
    }
}
