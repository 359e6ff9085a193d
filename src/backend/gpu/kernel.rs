//! The kernel helper every GPU kernel is built from (above the context, below the
//! kernels): a WGSL source described once, with its bindings by name, compiled once,
//! and the one per-element kernel type.
//!
//! Entry points: [`Shader`] (the static description a kernel file exports as `SHADER`:
//! its WGSL file, prelude, generated constants and binding table), [`Binding`] and its
//! constructors [`uniform`], [`read`], [`read_write`], [`Kernel`] (one compiled
//! [`wgpu::ShaderModule`] and bind group layout; [`Kernel::pipeline`] per entry point,
//! [`Kernel::bind`] from named buffers), [`PerElement`] (an entry point run one thread
//! per element: every kernel's record, record through a dispatcher, and run alone)
//! and [`constants_header`].
//!
//! Each kernel is a pair `src/backend/gpu/kernels/x.rs` + `shaders/x.wgsl`: the Rust
//! file owns the pipelines of the WGSL file of the same name ([`super::kernels`] lists
//! them all). `shaders/common.wgsl` is the shared prelude of the particle kernels
//! ([`Prelude::Common`]), not a kernel: it declares the structs more than one kernel
//! reads, once. Every source is preceded by a generated header ([`constants_header`])
//! that defines `WORKGROUP_SIZE` from [`super::layout::WORKGROUP_SIZE`], so no shader
//! spells the workgroup size as a literal.
//!
//! A binding's name is the name of its WGSL variable (`tests/integration/gpu_layout.rs` checks that
//! every table matches its shader: names, binding numbers, uniform or storage, access).

use super::context::GpuContext;
use super::dispatch::{Direct, Dispatch};
use super::layout::{WORKGROUP_SIZE, groups_for};
use crate::backend::error::GpuError;

/// How a buffer is bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>` (`read_only`) or `var<storage, read_write>`.
    Storage { read_only: bool },
}

/// One `@binding(i)` of a kernel's bind group 0; `i` is its index in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Binding {
    /// The WGSL variable's name.
    pub name: &'static str,
    pub kind: BindingKind,
    /// Bound only in the kernel's held variant ([`held`]; the table's last entries).
    pub held: bool,
}

/// A uniform buffer bound as WGSL variable `name`.
pub const fn uniform(name: &'static str) -> Binding {
    Binding {
        name,
        kind: BindingKind::Uniform,
        held: false,
    }
}

/// A read-only storage buffer bound as WGSL variable `name`.
pub const fn read(name: &'static str) -> Binding {
    Binding {
        name,
        kind: BindingKind::Storage { read_only: true },
        held: false,
    }
}

/// A read-write storage buffer bound as WGSL variable `name`.
pub const fn read_write(name: &'static str) -> Binding {
    Binding {
        name,
        kind: BindingKind::Storage { read_only: false },
        held: false,
    }
}

/// `b` bound only in the held variant of its kernel (a scene with a held field: the
/// held forces carried in particle order, `set {s} held`, see
/// [`super::kernels::fields`]). A shader's held bindings come last in its table, and
/// every WGSL line that names them ends with [`HELD_TAG`].
pub const fn held(b: Binding) -> Binding {
    Binding { held: true, ..b }
}

/// The override constants of a held variant of `groups` held groups (its
/// `HELD_GROUPS`; none for 0, the variant without).
pub fn held_constants(groups: u32) -> Vec<(&'static str, f64)> {
    if groups > 0 {
        vec![("HELD_GROUPS", groups as f64)]
    } else {
        Vec::new()
    }
}

/// The end of a WGSL line that only the held variant of its kernel compiles
/// ([`Shader::source_for`]).
pub const HELD_TAG: &str = "// held";

/// A small WGSL piece more than one kernel includes (after the prelude, before the
/// kernel's own source; [`Shader::pieces`]): the file `shaders/{name}.wgsl`, which
/// names the functions its includer provides.
#[derive(Debug)]
pub struct Piece {
    /// The file stem: `shaders/{name}.wgsl`.
    pub name: &'static str,
    /// The file's text (`include_str!`).
    pub source: &'static str,
}

/// `shaders/sorted_search.wgsl`: `in_sorted(x, len)`, whether `x` is among the first
/// `len` entries of an ascending list the includer reads through `sorted_at(k)` (the
/// candidates' deaths, the compaction's drops).
pub const SORTED_SEARCH: Piece = Piece {
    name: "sorted_search",
    source: include_str!("../../../shaders/sorted_search.wgsl"),
};

/// Every shared piece.
pub const ALL_PIECES: [&Piece; 1] = [&SORTED_SEARCH];

/// What precedes a kernel's own source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prelude {
    /// Only the generated constants.
    Constants,
    /// The generated constants and `shaders/common.wgsl` (the shared structs
    /// `SimParams`, `TableRef`, `PairRule`, `ListParams`, the grid hash,
    /// `linear_index`).
    Common,
}

/// A WGSL source and how to bind it: what a kernel file exports as `SHADER`.
#[derive(Debug)]
pub struct Shader {
    /// The file stem: `shaders/{name}.wgsl`, owned by `src/backend/gpu/kernels/{name}.rs`.
    pub name: &'static str,
    /// The file's text (`include_str!`).
    pub source: &'static str,
    pub prelude: Prelude,
    /// `const`s generated into the header besides `WORKGROUP_SIZE`: `(name, value)`.
    pub constants: &'static [(&'static str, u32)],
    /// Bind group 0, in binding order (the [`held`] ones last).
    pub bindings: &'static [Binding],
    /// The shared pieces it includes, in order.
    pub pieces: &'static [&'static Piece],
    /// The entry points the Rust side builds pipelines for.
    pub entry_points: &'static [&'static str],
}

/// The shared prelude of the particle kernels.
pub const COMMON_SOURCE: &str = include_str!("../../../shaders/common.wgsl");

/// The generated header: `WORKGROUP_SIZE` and the shader's own `constants`.
pub fn constants_header(constants: &[(&str, u32)]) -> String {
    let mut s = format!(
        "// Generated by src/backend/gpu/kernel.rs (layout::WORKGROUP_SIZE).\nconst WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n"
    );
    for (name, value) in constants {
        s.push_str(&format!("const {name}: u32 = {value}u;\n"));
    }
    s
}

impl Shader {
    /// The text compiled in the held variant (every line; see [`Self::full_source_for`]).
    pub fn full_source(&self) -> String {
        self.full_source_for(true)
    }

    /// The text compiled: the generated header, the prelude, the pieces, the kernel's
    /// source ([`Self::source_for`] `held`).
    pub fn full_source_for(&self, held: bool) -> String {
        let mut s = constants_header(self.constants);
        if self.prelude == Prelude::Common {
            s.push_str(COMMON_SOURCE);
            s.push('\n');
        }
        for p in self.pieces {
            s.push_str(p.source);
            s.push('\n');
        }
        s.push_str(&self.source_for(held));
        s
    }

    /// The kernel's own source: without `held`, its lines ending with [`HELD_TAG`]
    /// left out (the held bindings and what reads them).
    pub fn source_for(&self, held: bool) -> std::borrow::Cow<'static, str> {
        if held || !self.has_held() {
            return self.source.into();
        }
        let mut s = String::with_capacity(self.source.len());
        for l in self.source.lines() {
            if !l.trim_end().ends_with(HELD_TAG) {
                s.push_str(l);
                s.push('\n');
            }
        }
        s.into()
    }

    /// Whether the kernel has a held variant (held bindings).
    pub fn has_held(&self) -> bool {
        self.bindings.iter().any(|b| b.held)
    }

    /// The bindings of the variant (`held`: all; else without the held ones).
    pub fn bindings_for(&self, held: bool) -> impl Iterator<Item = &'static Binding> {
        self.bindings.iter().filter(move |b| held || !b.held)
    }

    /// Storage buffers the kernel binds (against `max_storage_buffers_per_shader_stage`)
    /// in its variant (`held`: with the held bindings).
    pub fn storage_bindings(&self, held: bool) -> u32 {
        self.bindings_for(held)
            .filter(|b| matches!(b.kind, BindingKind::Storage { .. }))
            .count() as u32
    }
}

/// A compiled [`Shader`]: one module, one bind group layout, and the pipelines built
/// from them.
pub struct Kernel {
    pub shader: &'static Shader,
    /// The variant compiled: with the held bindings ([`held`]).
    pub held: bool,
    module: wgpu::ShaderModule,
    pub layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
}

impl Kernel {
    /// Compiles `shader` once (a compile error comes back as [`GpuError::Shader`]),
    /// without its held bindings.
    pub fn new(ctx: &GpuContext, shader: &'static Shader) -> Result<Kernel, GpuError> {
        Kernel::new_for(ctx, shader, false)
    }

    /// Compiles `shader`'s variant: `held`, with its held bindings ([`held`]).
    pub fn new_for(
        ctx: &GpuContext,
        shader: &'static Shader,
        held: bool,
    ) -> Result<Kernel, GpuError> {
        let module = ctx.module(shader.name, &shader.full_source_for(held))?;
        let entries: Vec<wgpu::BindGroupLayoutEntry> = shader
            .bindings_for(held)
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match b.kind {
                        BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                        BindingKind::Storage { read_only } => {
                            wgpu::BufferBindingType::Storage { read_only }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(shader.name),
                entries: &entries,
            });
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(shader.name),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        Ok(Kernel {
            shader,
            held,
            module,
            layout,
            pipeline_layout,
        })
    }

    /// The pipeline of `entry`, specialised by the override `constants`.
    pub fn pipeline(
        &self,
        ctx: &GpuContext,
        entry: &str,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let label = format!("{} {entry}", self.shader.name);
        ctx.pipeline(
            &label,
            &self.module,
            entry,
            &self.pipeline_layout,
            constants,
        )
    }

    /// The per-element kernel of `entry`, specialised by the override `constants`.
    pub fn per_element(
        &self,
        ctx: &GpuContext,
        entry: &str,
        constants: &[(&str, f64)],
    ) -> Result<PerElement, GpuError> {
        Ok(PerElement {
            pipeline: self.pipeline(ctx, entry, constants)?,
        })
    }

    /// A bind group binding each of the variant's names to the buffer given for it
    /// (whole). Every binding must be given, and nothing else.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        buffers: &[(&str, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        let name = self.shader.name;
        if let Some((extra, _)) = buffers
            .iter()
            .find(|(n, _)| !self.shader.bindings_for(self.held).any(|b| b.name == *n))
        {
            return Err(GpuError::Validation(format!(
                "kernel `{name}` has no binding `{extra}`"
            )));
        }
        let entries = self
            .shader
            .bindings_for(self.held)
            .enumerate()
            .map(|(i, b)| {
                let buf = buffers
                    .iter()
                    .find(|(n, _)| *n == b.name)
                    .map(|(_, buf)| *buf)
                    .ok_or_else(|| {
                        GpuError::Validation(format!(
                            "kernel `{name}`: no buffer given for binding `{}`",
                            b.name
                        ))
                    })?;
                Ok(wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: buf.as_entire_binding(),
                })
            })
            .collect::<Result<Vec<_>, GpuError>>()?;
        Ok(ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(name),
            layout: &self.layout,
            entries: &entries,
        }))
    }
}

/// One entry point of a kernel, run one thread per element: it owns its pipeline and
/// is how every per-element dispatch of the backend is recorded (`WORKGROUP_SIZE`-thread
/// groups, split in 2-D past the device's per-dimension limit).
pub struct PerElement {
    pipeline: wgpu::ComputePipeline,
}

impl PerElement {
    /// Records the dispatch over `n` elements with bind group 0 = `bg`.
    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        self.record_with(ctx, pass, bg, n, &mut Direct);
    }

    /// [`Self::record`] through the dispatcher `d` (direct, indirect from a buffer, or
    /// only listed).
    pub fn record_with(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
        d: &mut impl Dispatch,
    ) {
        let (x, y) = ctx.dispatch(groups_for(n));
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bg, &[]);
        d.dispatch(pass, x, y);
    }

    /// Records the dispatch of `groups` workgroups of one shape, `(groups, 1, 1)`, not
    /// one thread per element (the list's `decide`: one; the bodies' `reduce`: one per
    /// body). Nothing for none.
    pub fn record_groups(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        groups: u32,
    ) {
        if groups > 0 {
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, bg, &[]);
            pass.dispatch_workgroups(groups, 1, 1);
        }
    }

    /// For conformance tests: runs the kernel alone over `n` elements, in its own
    /// submission, and waits for it (read its outputs back with
    /// [`GpuContext::read_back`]).
    pub fn run_alone(
        &self,
        ctx: &GpuContext,
        bg: &wgpu::BindGroup,
        n: u32,
    ) -> Result<(), GpuError> {
        ctx.submit_pass(|pass| self.record(ctx, pass, bg, n));
        ctx.wait()
    }
}

// The body reduction's tree (`shaders/bodies.wgsl`) halves the workgroup; 256 is
// WebGPU's default `max_compute_invocations_per_workgroup`.
const _: () = assert!(WORKGROUP_SIZE.is_power_of_two() && WORKGROUP_SIZE <= 256);
