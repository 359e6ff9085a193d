//! `softsub info`: what this machine offers a run — the CPU and its SIMD levels (the
//! CPU backend's vector kernels, [`crate::simd`]), then the GPU adapters and the limits
//! that matter.
//!
//! Entry point: [`info`].

/// Prints the CPU section, then the adapters.
pub fn info() -> anyhow::Result<()> {
    print_cpu();
    print_adapters()
}

/// The processor, its SIMD levels, and the level a CPU run takes.
fn print_cpu() {
    use crate::simd;
    println!("cpu: {}", cpu_name());
    println!("  threads:            {}", rayon::current_num_threads());
    let names: Vec<&str> = simd::supported().iter().map(|l| l.name()).collect();
    println!("  SIMD levels:        {}", names.join(", "));
    match simd::from_env() {
        Ok(level) => println!(
            "  SIMD level of runs: {level} ({} lanes{})",
            level.lanes(),
            match std::env::var(simd::ENV) {
                Ok(v) => format!(", {}={v}", simd::ENV),
                Err(_) => format!(", the best; {} forces a lower one", simd::ENV),
            }
        ),
        Err(e) => println!("  SIMD level of runs: none: {e}"),
    }
}

/// The processor's model name (`/proc/cpuinfo`), or the architecture.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name") || l.starts_with("Model"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// The GPU adapters and the limits that matter.
fn print_adapters() -> anyhow::Result<()> {
    use crate::backend::gpu::context;
    let inst = context::instance();
    let list = context::adapters(&inst);
    println!("gpu backend runs: {}", crate::backend::factory::GPU_RUNS);
    if list.is_empty() {
        println!("no GPU adapter found; {}", context::NO_ADAPTER_FIX);
        return Ok(());
    }
    for (k, a) in list.iter().enumerate() {
        let i = a.get_info();
        let l = a.limits();
        let f = a.features();
        println!(
            "adapter {k}: {}{}",
            i.name,
            if context::is_hardware(&i) {
                ""
            } else {
                " (software; `auto` will not pick it)"
            }
        );
        println!("  backend:            {:?}", i.backend);
        println!("  device type:        {:?}", i.device_type);
        println!("  driver:             {} {}", i.driver, i.driver_info);
        println!("  max buffer size:    {} bytes", l.max_buffer_size);
        println!(
            "  max storage binding: {} bytes",
            l.max_storage_buffer_binding_size
        );
        println!(
            "  max workgroup size: {} x {} x {}, {} invocations",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z,
            l.max_compute_invocations_per_workgroup
        );
        println!(
            "  storage buffers per stage: {}",
            l.max_storage_buffers_per_shader_stage
        );
        println!(
            "  subgroups:          {}",
            if f.contains(wgpu::Features::SUBGROUP) {
                "yes"
            } else {
                "no"
            }
        );
        println!(
            "  timestamps:         {}",
            if f.contains(wgpu::Features::TIMESTAMP_QUERY) {
                "yes"
            } else {
                "no"
            }
        );
    }
    Ok(())
}
