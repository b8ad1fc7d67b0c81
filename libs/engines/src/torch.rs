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
