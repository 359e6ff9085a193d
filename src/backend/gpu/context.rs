//! Instance, adapter and device: picking an adapter, requesting the limits a scene
//! needs, and the small helpers every kernel uses: buffers (all created through
//! [`GpuContext::buffer`], which records them; their [`Usage`]), shader modules and
//! pipelines compiled in error scopes, dispatch sizes, blocking map and read-back.
//!
//! The context is the GPU backend's bottom layer (above only [`super::layout`] and
//! [`super::dispatch`]): buffers, kernels, passes and the solver are built on it.

use crate::backend::error::GpuError;
use std::sync::{Arc, Mutex};

/// What a buffer is for, which fixes its wgpu usage and its padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Usage {
    /// Bound as storage; also copied to and from.
    Storage,
    /// Bound as a uniform; written from the CPU.
    Uniform,
    /// Mapped for reading on the CPU; copied into.
    Staging,
    /// Bound as storage (a kernel writes it) and read as indirect dispatch arguments.
    Indirect,
}

impl Usage {
    /// The wgpu usage flags.
    pub fn flags(self) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as B;
        match self {
            Usage::Storage => B::STORAGE | B::COPY_DST | B::COPY_SRC,
            Usage::Uniform => B::UNIFORM | B::COPY_DST,
            Usage::Staging => B::MAP_READ | B::COPY_DST,
            Usage::Indirect => B::STORAGE | B::INDIRECT | B::COPY_DST | B::COPY_SRC,
        }
    }

    /// The bytes allocated for `raw` bytes of content: at least one 4-byte word
    /// (16 bytes for a uniform), a multiple of that.
    pub fn padded(self, raw: u64) -> u64 {
        let unit = match self {
            Usage::Uniform => 16,
            Usage::Storage | Usage::Staging | Usage::Indirect => 4,
        };
        raw.max(unit).next_multiple_of(unit)
    }
}

/// Backends tried, in order of preference (GL last: its compute support varies).
fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Gl => 2,
        _ => 3,
    }
}

fn device_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// True for an adapter that is real hardware (not lavapipe/llvmpipe/SwiftShader/WARP).
pub fn is_hardware(info: &wgpu::AdapterInfo) -> bool {
    info.device_type != wgpu::DeviceType::Cpu
}

/// A new instance over the primary backends (Vulkan, Metal, DX12; `WGPU_BACKEND`
/// overrides). GL is left out: its compute support varies.
pub fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    if std::env::var_os("WGPU_BACKEND").is_none() {
        desc.backends = wgpu::Backends::PRIMARY;
    }
    wgpu::Instance::new(desc)
}

/// Every adapter, best first.
pub fn adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut list = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY));
    list.sort_by_key(|a| {
        let i = a.get_info();
        (backend_rank(i.backend), device_rank(i.device_type))
    });
    list
}

/// The message for "no adapter", naming the fix.
pub const NO_ADAPTER_FIX: &str = "install a Vulkan driver (on Debian: `apt install mesa-vulkan-drivers`, which includes the lavapipe CPU driver) or use `--backend cpu`";

/// The adapter to run on: the best one, or with `only_hardware` the best hardware one.
pub fn pick_adapter(
    instance: &wgpu::Instance,
    only_hardware: bool,
) -> Result<wgpu::Adapter, GpuError> {
    let list = adapters(instance);
    if list.is_empty() {
        return Err(GpuError::NoAdapter(NO_ADAPTER_FIX.into()));
    }
    let found = list
        .into_iter()
        .filter(|a| backend_rank(a.get_info().backend) < 3)
        .find(|a| !only_hardware || is_hardware(&a.get_info()));
    match found {
        Some(a) => Ok(a),
        None if only_hardware => Err(GpuError::NoHardwareAdapter),
        None => Err(GpuError::NoAdapter(NO_ADAPTER_FIX.into())),
    }
}

/// An open device with its queue, and the errors it reported asynchronously.
pub struct GpuContext {
    pub adapter: wgpu::Adapter,
    pub info: wgpu::AdapterInfo,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// The limits the device was created with (the adapter's own).
    pub limits: wgpu::Limits,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Option<String>>>,
    allocations: Mutex<Vec<(String, u64)>>,
    modules: Mutex<Vec<String>>,
}

impl GpuContext {
    /// Opens the best adapter (with `only_hardware`, refusing CPU device types).
    pub fn new(only_hardware: bool) -> Result<GpuContext, GpuError> {
        let inst = instance();
        let adapter = pick_adapter(&inst, only_hardware)?;
        GpuContext::from_adapter(adapter)
    }

    /// Opens `adapter`, requesting its own limits (so a scene can use all its device
    /// offers: buffer sizes, storage buffers per stage, workgroups per dimension).
    pub fn from_adapter(adapter: wgpu::Adapter) -> Result<GpuContext, GpuError> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor {
            label: Some("softsub"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| GpuError::Device(format!("{} ({:?}): {e}", info.name, info.backend)))?;
        let lost = Arc::new(Mutex::new(None));
        let uncaptured = Arc::new(Mutex::new(None));
        {
            let lost = lost.clone();
            device.set_device_lost_callback(move |reason, msg| {
                if let Ok(mut l) = lost.lock() {
                    *l = Some(format!("{reason:?}: {msg}"));
                }
            });
            let unc = uncaptured.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                log::error!("GPU error: {e}");
                if let Ok(mut u) = unc.lock()
                    && u.is_none()
                {
                    *u = Some(e.to_string());
                }
            }));
        }
        Ok(GpuContext {
            adapter,
            info,
            device,
            queue,
            limits,
            lost,
            uncaptured,
            allocations: Mutex::new(Vec::new()),
            modules: Mutex::new(Vec::new()),
        })
    }

    /// Fails if the device was lost or reported an error since the last check.
    pub fn check(&self) -> Result<(), GpuError> {
        if let Some(m) = self.lost.lock().ok().and_then(|l| l.clone()) {
            return Err(GpuError::DeviceLost(m));
        }
        if let Some(m) = self.uncaptured.lock().ok().and_then(|mut u| u.take()) {
            return Err(GpuError::Validation(m));
        }
        Ok(())
    }

    /// Blocks until the queue is idle.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        self.check()
    }

    /// Waits for submission `idx` (and those before it) only.
    pub fn wait_for(&self, idx: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(idx),
                timeout: None,
            })
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        self.check()
    }

    /// One line describing the device.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}, driver {} {})",
            self.info.name,
            self.info.backend,
            self.info.device_type,
            self.info.driver,
            self.info.driver_info
        )
    }

    /// A buffer of exactly `size` bytes, recorded in [`Self::allocations`]: every
    /// buffer the backend creates goes through here.
    pub fn buffer(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        if let Ok(mut a) = self.allocations.lock() {
            a.push((label.to_string(), size));
        }
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        })
    }

    /// Every buffer created through [`Self::buffer`] so far: `(label, bytes)`, in order.
    pub fn allocations(&self) -> Vec<(String, u64)> {
        self.allocations
            .lock()
            .map(|a| a.clone())
            .unwrap_or_default()
    }

    /// The label of every shader module compiled so far, in order.
    pub fn compiled_modules(&self) -> Vec<String> {
        self.modules.lock().map(|m| m.clone()).unwrap_or_default()
    }

    /// A storage buffer initialised from `data` (at least 4 bytes).
    pub fn storage_init(&self, label: &str, data: &[u8]) -> wgpu::Buffer {
        let buf = self.storage(label, data.len() as u64);
        if !data.is_empty() {
            self.queue.write_buffer(&buf, 0, data);
        }
        buf
    }

    /// A zeroed storage buffer of `size` bytes (at least 4).
    pub fn storage(&self, label: &str, size: u64) -> wgpu::Buffer {
        let u = Usage::Storage;
        self.buffer(label, u.padded(size), u.flags())
    }

    /// A uniform buffer holding `data`.
    pub fn uniform(&self, label: &str, data: &[u8]) -> wgpu::Buffer {
        let u = Usage::Uniform;
        let buf = self.buffer(label, u.padded(data.len() as u64), u.flags());
        self.queue.write_buffer(&buf, 0, data);
        buf
    }

    /// Compiles the WGSL `source` inside an error scope, so a shader error comes back
    /// as an error (recorded in [`Self::compiled_modules`]).
    pub fn module(&self, label: &str, source: &str) -> Result<wgpu::ShaderModule, GpuError> {
        if let Ok(mut m) = self.modules.lock() {
            m.push(label.to_string());
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader(format!("{label}: {e}")));
        }
        Ok(module)
    }

    /// A compute pipeline of `entry` in `module`, with override `constants`, built
    /// inside an error scope.
    pub fn pipeline(
        &self,
        label: &str,
        module: &wgpu::ShaderModule,
        entry: &str,
        layout: &wgpu::PipelineLayout,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader(format!("{label}: {e}")));
        }
        Ok(pipeline)
    }

    /// Workgroup counts `(x, y)` covering `groups` workgroups within the device's limit.
    pub fn dispatch(&self, groups: u32) -> (u32, u32) {
        super::layout::dispatch_size(groups, self.limits.max_compute_workgroups_per_dimension)
    }

    /// Records one compute pass with `record` and submits it (tests, setup).
    pub fn submit_pass(&self, record: impl FnOnce(&mut wgpu::ComputePass<'_>)) {
        self.submit_pass_then("pass", record, |_| {});
    }

    /// Records one compute pass labelled `label` with `record`, then what `after`
    /// adds to the encoder (copies), and submits them.
    pub fn submit_pass_then(
        &self,
        label: &str,
        record: impl FnOnce(&mut wgpu::ComputePass<'_>),
        after: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> wgpu::SubmissionIndex {
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes: None,
            });
            record(&mut pass);
        }
        after(&mut enc);
        self.queue.submit([enc.finish()])
    }

    /// Records what `record` adds to a command encoder (copies, clears) and submits it.
    pub fn submit_encoder(
        &self,
        record: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> wgpu::SubmissionIndex {
        let mut enc = self.device.create_command_encoder(&Default::default());
        record(&mut enc);
        self.queue.submit([enc.finish()])
    }

    /// Copies `buffer`'s first `size` bytes back to the CPU, blocking (tests, setup).
    pub fn read_back(&self, buffer: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
        let u = Usage::Staging;
        let size = u.padded(size);
        let staging = self.buffer("read back", size, u.flags());
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        self.map_blocking(&staging, "reading a buffer back", |bytes| bytes.to_vec())
    }

    /// Reads `n` u32s of `buffer` back (blocking; tests, setup).
    pub fn read_u32(&self, buffer: &wgpu::Buffer, n: usize) -> Result<Vec<u32>, GpuError> {
        let bytes = self.read_back(buffer, n as u64 * 4)?;
        Ok(bytemuck::cast_slice::<u8, u32>(&bytes[..n * 4]).to_vec())
    }

    /// Maps `staging` (after the submission that filled it), waits, hands its bytes to
    /// `read` and unmaps. A failed map is reported as [`GpuError::DeviceLost`] naming
    /// `what` (wgpu fails a pending map when the device is lost).
    pub fn map_blocking<T>(
        &self,
        staging: &wgpu::Buffer,
        what: &str,
        read: impl FnOnce(&[u8]) -> T,
    ) -> Result<T, GpuError> {
        self.map_blocking_after(staging, None, what, read)
    }

    /// [`Self::map_blocking`] waiting for submission `after` only (`None`: for every
    /// submission): the one that wrote `staging`, so that later ones keep running.
    pub fn map_blocking_after<T>(
        &self,
        staging: &wgpu::Buffer,
        after: Option<wgpu::SubmissionIndex>,
        what: &str,
        read: impl FnOnce(&[u8]) -> T,
    ) -> Result<T, GpuError> {
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        match after {
            None => self.wait()?,
            Some(idx) => self.wait_for(idx)?,
        }
        rx.recv()
            .map_err(|_| GpuError::DeviceLost(format!("{what}: the map never completed")))?
            .map_err(|e| GpuError::DeviceLost(format!("{what}: {e}")))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Validation(e.to_string()))?;
            read(&view)
        };
        staging.unmap();
        Ok(out)
    }
}
