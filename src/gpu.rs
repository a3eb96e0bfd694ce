//! Compute devices: the pure-Rust CPU backend (flex) and wgpu (WebGPU in the browser, any native
//! adapter elsewhere). The device is chosen once at the edge (CLI, wasm entry) and cloned.

use burn::tensor::{Device, Tensor, TensorData};

/// A wgpu device with a description of the adapter it runs on.
#[derive(Clone)]
pub struct WgpuDevice {
    pub device: Device,
    /// The adapter's name, backend and driver as wgpu reports them.
    pub adapter: String,
    /// Whether the adapter is a CPU implementation (SwiftShader, llvmpipe), as wgpu reports it.
    pub software: bool,
}

/// The CPU backend (what `--backend ndarray` and `--backend flex` name).
pub fn cpu() -> Device {
    Device::flex()
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {:?} {:?})",
        info.name, info.backend, info.device_type, info.driver, info.driver_info
    )
}

thread_local! {
    /// The device [`wgpu_async`] initialised: burn's runtime can be initialised only once.
    static WGPU: std::cell::RefCell<Option<WgpuDevice>> = const { std::cell::RefCell::new(None) };
}

/// Initialises wgpu on the first call and hands out that device afterwards; an error says why
/// no adapter could be had (a later call tries again).
pub async fn wgpu_async() -> Result<WgpuDevice, String> {
    if let Some(w) = WGPU.with_borrow(Clone::clone) {
        return Ok(w);
    }
    let w = init_wgpu_async().await?;
    WGPU.set(Some(w.clone()));
    Ok(w)
}

async fn init_wgpu_async() -> Result<WgpuDevice, String> {
    let (device, setup) = Device::wgpu_options()
        .init_with_setup_async()
        .await
        .map_err(|e| e.to_string())?;
    let info = setup.adapter.get_info();
    let software = info.device_type == wgpu::DeviceType::Cpu;
    let adapter = describe(&info);
    #[cfg(target_arch = "wasm32")]
    let adapter = match browser_adapter_info().await {
        Some(info) => format!("{info}; {adapter}"),
        None => adapter,
    };
    Ok(WgpuDevice {
        device,
        adapter,
        software,
    })
}

/// The browser's own description of its WebGPU adapter (`GPUAdapterInfo`: vendor, architecture,
/// device, description), which wgpu does not pass on.
#[cfg(target_arch = "wasm32")]
async fn browser_adapter_info() -> Option<String> {
    use js_sys::{Function, Promise, Reflect};
    use wasm_bindgen::{JsCast, JsValue};
    let get = |o: &JsValue, k: &str| Reflect::get(o, &JsValue::from_str(k)).ok();
    // `navigator` of the page or of the worker.
    let gpu = get(&get(&js_sys::global(), "navigator")?, "gpu")?;
    let request: Function = get(&gpu, "requestAdapter")?.dyn_into().ok()?;
    let promise: Promise = request.call0(&gpu).ok()?.dyn_into().ok()?;
    let adapter = wasm_bindgen_futures::JsFuture::from(promise).await.ok()?;
    let info = get(&adapter, "info")?;
    let field = |k| {
        get(&info, k)
            .and_then(|v| v.as_string())
            .unwrap_or_default()
    };
    Some(format!(
        "vendor {:?}, architecture {:?}, device {:?}, description {:?}",
        field("vendor"),
        field("architecture"),
        field("device"),
        field("description")
    ))
}

/// Native, blocking form of [`wgpu_async`].
#[cfg(not(target_arch = "wasm32"))]
pub fn wgpu_native() -> Result<WgpuDevice, String> {
    let (device, setup) = Device::wgpu_options()
        .init_with_setup()
        .map_err(|e| e.to_string())?;
    let info = setup.adapter.get_info();
    Ok(WgpuDevice {
        device,
        adapter: describe(&info),
        software: info.device_type == wgpu::DeviceType::Cpu,
    })
}

/// A small known computation (GeM pooling and a matrix product) whose exact values
/// [`selftest_expected`] gives; used to check a device end to end.
pub async fn selftest(device: &Device) -> Result<Vec<f32>, String> {
    let x: Vec<f32> = (0..24).map(|i| i as f32 / 4.0).collect();
    let t = Tensor::<3>::from_data(TensorData::new(x, [2, 3, 4]), device);
    let pooled = crate::retrieve::gem_tensor(t.clone(), crate::retrieve::GEM_P);
    let gram = pooled.clone().matmul(pooled.transpose());
    let data = Tensor::cat(vec![gram.reshape([4]), t.sum().reshape([1])], 0)
        .into_data_async()
        .await
        .map_err(|e| format!("reading back the self-test tensor: {e}"))?;
    data.try_to_vec::<f32>().map_err(|e| format!("{e:?}"))
}

/// The self-test's values computed in f64 on the host: the 2×2 Gram matrix of the GeM
/// descriptors, then the sum of all inputs.
pub fn selftest_expected() -> Vec<f32> {
    let gem_row = |b: usize, c: usize| {
        let m: f64 = (0..4)
            .map(|n| (((b * 12 + c * 4 + n) as f64 / 4.0).max(1e-6)).powi(3))
            .sum::<f64>()
            / 4.0;
        m.cbrt()
    };
    let d: Vec<Vec<f64>> = (0..2)
        .map(|b| (0..3).map(|c| gem_row(b, c)).collect())
        .collect();
    let dot = |i: usize, j: usize| (0..3).map(|c| d[i][c] * d[j][c]).sum::<f64>() as f32;
    let total: f64 = (0..24).map(|i| i as f64 / 4.0).sum();
    vec![dot(0, 0), dot(0, 1), dot(1, 0), dot(1, 1), total as f32]
}
