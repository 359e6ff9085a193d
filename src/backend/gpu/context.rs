//! Instance, adapter and device: picking an adapter, requesting the limits a scene
//! needs, and the small helpers every kernel uses (buffers, layouts, pipelines,
//! blocking read-back for tests).

use super::GpuError;
use std::sync::{Arc, Mutex};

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
                if let Ok(mut u) = unc.lock() {
                    if u.is_none() {
                        *u = Some(e.to_string());
                    }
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

    /// Checks a storage buffer of `size` bytes against the device's limits.
    pub fn check_storage_size(&self, what: &str, size: u64) -> Result<(), GpuError> {
        check_size(&self.limits, what, size, true)
    }

    /// A storage buffer initialised from `data` (at least 4 bytes).
    pub fn storage_init(
        &self,
        label: &str,
        data: &[u8],
        extra: wgpu::BufferUsages,
    ) -> wgpu::Buffer {
        let size = (data.len() as u64).max(4).next_multiple_of(4);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC
                | extra,
            mapped_at_creation: false,
        });
        if !data.is_empty() {
            self.queue.write_buffer(&buf, 0, data);
        }
        buf
    }

    /// A zeroed storage buffer of `size` bytes (at least 4).
    pub fn storage(&self, label: &str, size: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(4).next_multiple_of(4),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    }

    /// A uniform buffer holding `data`.
    pub fn uniform(&self, label: &str, data: &[u8]) -> wgpu::Buffer {
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (data.len() as u64).max(16).next_multiple_of(16),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buf, 0, data);
        buf
    }

    /// A bind group layout of compute-visible buffers: `Some(true)` read-only storage,
    /// `Some(false)` read-write storage, `None` uniform; bindings numbered 0, 1, ….
    pub fn layout(&self, label: &str, kinds: &[Option<bool>]) -> wgpu::BindGroupLayout {
        let entries: Vec<wgpu::BindGroupLayoutEntry> = kinds
            .iter()
            .enumerate()
            .map(|(i, k)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match k {
                        None => wgpu::BufferBindingType::Uniform,
                        Some(ro) => wgpu::BufferBindingType::Storage { read_only: *ro },
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        self.device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries: &entries,
            })
    }

    /// A bind group binding `buffers` whole, in order.
    pub fn bind(
        &self,
        label: &str,
        layout: &wgpu::BindGroupLayout,
        buffers: &[&wgpu::Buffer],
    ) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout,
            entries: &entries,
        })
    }

    /// A compute pipeline of `entry` in the WGSL `source`, with override `constants`,
    /// compiled inside an error scope so a shader error comes back as an error.
    pub fn pipeline(
        &self,
        label: &str,
        source: &str,
        entry: &str,
        layout: &wgpu::BindGroupLayout,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        let pl = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(layout)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(&pl),
                module: &module,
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

    /// Records `pipeline` with bind group 0 = `bg` over `n` elements, one thread each
    /// (`WORKGROUP_SIZE`-thread groups, split in 2-D past the per-dimension limit): the
    /// dispatch every per-particle kernel uses.
    pub fn record_per_element(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipeline: &wgpu::ComputePipeline,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        let (x, y) = self.dispatch(super::layout::groups_for(n));
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bg, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Copies `buffer`'s first `size` bytes back to the CPU, blocking (tests, setup).
    pub fn read_back(&self, buffer: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
        let size = size.max(4).next_multiple_of(4);
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?
            .map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        let out = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Validation(e.to_string()))?
            .to_vec();
        staging.unmap();
        Ok(out)
    }
}

/// Checks a buffer of `size` bytes against `max_buffer_size` and, when it is bound as
/// storage, `max_storage_buffer_binding_size`.
pub fn check_size(
    limits: &wgpu::Limits,
    what: &str,
    size: u64,
    storage: bool,
) -> Result<(), GpuError> {
    if size > limits.max_buffer_size {
        return Err(GpuError::TooLarge {
            what: what.into(),
            size,
            limit: limits.max_buffer_size,
            name: "max_buffer_size",
        });
    }
    if storage && size > limits.max_storage_buffer_binding_size {
        return Err(GpuError::TooLarge {
            what: what.into(),
            size,
            limit: limits.max_storage_buffer_binding_size,
            name: "max_storage_buffer_binding_size",
        });
    }
    Ok(())
}
