//! libtorch: device selection and a description of what was linked.

use crate::EngineError;

/// What libtorch this process runs on.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TorchInfo {
    pub cuda_available: bool,
    pub cuda_devices: i64,
    pub cpu_threads: i32,
    pub device: String,
}

/// Makes glibc keep the memory libtorch frees for the next step instead of
/// handing it back to the kernel.
///
/// A training step allocates and frees the same few hundred tensors of up to a
/// few MiB each time. With glibc's defaults each of them above 128 KiB (its
/// threshold adapts only slowly) is a fresh `mmap`, page-faulted in as it is
/// written and unmapped when freed: `perf` put 14 % of a trainer step's CPU
/// time in the kernel's page-fault path. Served from a heap that is neither
/// trimmed nor unmapped, the pages are touched once (README, "Trainer speed").
/// Call it early, before the first large tensor. Returns whether glibc took all three settings.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // glibc's largest mmap threshold (32 MiB on 64-bit): tensors below it come from the heap.
        const MMAP_THRESHOLD: i32 = 32 << 20;
        // Freed memory at the heap's top is kept up to 1 GiB, and the heap grows 256 MiB at a time.
        const TRIM_THRESHOLD: i32 = 1 << 30;
        const TOP_PAD: i32 = 256 << 20;
        // SAFETY: mallopt takes two integers and changes only the allocator's parameters.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
                && libc::mallopt(libc::M_TOP_PAD, TOP_PAD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// CUDA when libtorch sees a GPU (the wheel is a CUDA build), else CPU.
pub fn select_device() -> tch::Device {
    tch::Device::cuda_if_available()
}

/// Probes libtorch with a small computation on the selected device.
pub fn probe() -> Result<TorchInfo, EngineError> {
    let device = select_device();
    let a = tch::Tensor::arange(6, (tch::Kind::Float, device)).view([2, 3]);
    let s = a.matmul(&a.transpose(0, 1));
    let trace: f64 = s.trace().double_value(&[]);
    // [[0,1,2],[3,4,5]] · its transpose has trace 0+1+4+9+16+25 = 55.
    if (trace - 55.0).abs() > 1e-6 {
        return Err(EngineError::Torch(format!("probe computed {trace}, expected 55")));
    }
    Ok(TorchInfo {
        cuda_available: tch::Cuda::is_available(),
        cuda_devices: tch::Cuda::device_count(),
        cpu_threads: tch::get_num_threads(),
        device: format!("{device:?}"),
    })
}
