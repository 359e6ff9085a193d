//! How a recorded dispatch is issued (the bottom of the GPU backend, beside
//! [`super::layout`]: it names no other file of it): [`Direct`], from an
//! indirect-arguments buffer a kernel wrote on the device ([`Indirect`]: the Verlet
//! list's rebuild), or only listed ([`Collect`]: the arguments [`Indirect`] will read,
//! planned once at setup). Every per-element kernel records through a [`Dispatch`]
//! ([`super::kernel::PerElement::record_with`]).

/// How a recorded dispatch of `(x, y, 1)` workgroups is issued.
pub trait Dispatch {
    /// Issues (or lists) the dispatch of `(x, y, 1)` workgroups on `pass`.
    fn dispatch(&mut self, pass: &mut wgpu::ComputePass<'_>, x: u32, y: u32);
}

/// Dispatches as given.
pub struct Direct;

impl Dispatch for Direct {
    fn dispatch(&mut self, pass: &mut wgpu::ComputePass<'_>, x: u32, y: u32) {
        pass.dispatch_workgroups(x, y, 1);
    }
}

/// Issues each dispatch from the next 12 bytes of an indirect-arguments buffer.
pub struct Indirect<'a> {
    pub args: &'a wgpu::Buffer,
    /// Byte offset of the next dispatch's arguments.
    pub next: u64,
}

impl Dispatch for Indirect<'_> {
    fn dispatch(&mut self, pass: &mut wgpu::ComputePass<'_>, _x: u32, _y: u32) {
        pass.dispatch_workgroups_indirect(self.args, self.next);
        self.next += 12;
    }
}

/// Lists each dispatch's `(x, y, 1)` instead of issuing it (the arguments
/// [`Indirect`] will read, in the same order).
#[derive(Default)]
pub struct Collect(pub Vec<u32>);

impl Dispatch for Collect {
    fn dispatch(&mut self, _pass: &mut wgpu::ComputePass<'_>, x: u32, y: u32) {
        self.0.extend([x, y, 1]);
    }
}
