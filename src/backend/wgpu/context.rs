//! Adapter discovery and the device context: one wgpu device and queue, the compiled pipelines
//! (one per [`Kernel`], built on first use), and buffer / dispatch helpers.

use super::shaders::{compose, Kernel};
use super::layout::GpuParams;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};
use wgpu::util::DeviceExt;

/// What an adapter is, for `cnerf info --backends` and for the choice of `auto`.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    /// A CPU (software) adapter such as llvmpipe: used for tests, never chosen by `auto`.
    pub software: bool,
    pub float_atomics: bool,
}

impl std::fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}, {}{}{})",
            self.name,
            self.backend,
            self.device_type,
            if self.driver.is_empty() { String::new() } else { format!(", driver {}", self.driver) },
            if self.float_atomics { ", float atomics" } else { ", CAS-loop atomics" }
        )
    }
}

/// Vulkan, Metal and DX12, or what `WGPU_BACKEND` names (e.g. `WGPU_BACKEND=vulkan`).
fn backends() -> wgpu::Backends {
    wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY)
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends();
    wgpu::Instance::new(desc)
}

fn summary(a: &wgpu::Adapter) -> AdapterSummary {
    let i = a.get_info();
    AdapterSummary {
        name: i.name.clone(),
        backend: format!("{:?}", i.backend),
        device_type: format!("{:?}", i.device_type),
        driver: [i.driver.clone(), i.driver_info.clone()].into_iter().filter(|s| !s.is_empty()).collect::<Vec<_>>().join(" "),
        software: i.device_type == wgpu::DeviceType::Cpu,
        float_atomics: a.features().contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
    }
}

/// Every adapter wgpu finds (Vulkan, Metal, DX12), hardware first.
pub fn list_adapters() -> Vec<AdapterSummary> {
    let mut v: Vec<AdapterSummary> = pollster::block_on(instance().enumerate_adapters(backends())).iter().map(summary).collect();
    v.sort_by_key(|a| a.software);
    v
}

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no wgpu adapter found (Vulkan, Metal or DX12). On Debian, `apt-get install mesa-vulkan-drivers` provides the llvmpipe software adapter; or use --backend cpu")]
    NoAdapter,
    #[error("no hardware GPU adapter found (only software adapters: {0})")]
    NoHardwareAdapter(String),
    #[error("requesting a device from adapter {adapter}: {err}")]
    Device { adapter: String, err: String },
    #[error("wgpu: {0}")]
    Wgpu(String),
    #[error("the adapter cut a shader loop short ({0}); its loop limit is too low for this work")]
    LoopCut(String),
    #[error("{0} is not supported on the wgpu backend yet")]
    Unsupported(String),
    #[error("buffer of {bytes} bytes exceeds the adapter's storage-binding limit of {limit} bytes ({what})")]
    TooLarge { what: String, bytes: u64, limit: u64 },
}

/// Which adapters a context may be made from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterPick {
    /// Hardware only (what `auto` uses).
    Hardware,
    /// Hardware if any, else a software adapter (what `--backend wgpu` and the tests use).
    Any,
}

/// One device with its queue and compiled pipelines.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: AdapterSummary,
    /// Native float atomics in use for the gradient scatter (else the CAS loop).
    pub float_atomics: bool,
    pub max_binding: u64,
    pipelines: Mutex<HashMap<Kernel, wgpu::ComputePipeline>>,
    /// `CNERF_WGPU_PROFILE=1`: every dispatch runs alone and is timed (seconds, count per kernel).
    profile: Option<Mutex<HashMap<Kernel, (f64, u64)>>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuContext({})", self.adapter)
    }
}

impl GpuContext {
    /// Open a device. `CNERF_WGPU_NO_FLOAT_ATOMICS=1` forces the CAS-loop scatter.
    pub fn new(pick: AdapterPick) -> Result<Self, GpuError> {
        Self::open(pick, true)
    }

    /// As [`GpuContext::new`]; `float_atomics: false` uses the CAS-loop scatter even where the
    /// adapter has float atomics (tests cover both paths).
    pub fn open(pick: AdapterPick, float_atomics: bool) -> Result<Self, GpuError> {
        if !super::shaders::WIDTHS_SUPPORTED {
            return Err(GpuError::Unsupported(format!("a feature width of {} (this build's CNERF_FEATURES; the kernels need a multiple of 4 and the default MLP widths)", crate::renderer::FEATURES)));
        }
        let inst = instance();
        let mut adapters = pollster::block_on(inst.enumerate_adapters(backends()));
        adapters.sort_by_key(|a| a.get_info().device_type == wgpu::DeviceType::Cpu);
        let Some(adapter) = adapters.into_iter().next() else {
            return Err(GpuError::NoAdapter);
        };
        let s = summary(&adapter);
        if pick == AdapterPick::Hardware && s.software {
            return Err(GpuError::NoHardwareAdapter(s.to_string()));
        }
        let no_atomics = std::env::var("CNERF_WGPU_NO_FLOAT_ATOMICS").is_ok_and(|v| v == "1");
        let float_atomics = s.float_atomics && !no_atomics && float_atomics;
        let features = if float_atomics { wgpu::Features::SHADER_FLOAT32_ATOMIC } else { wgpu::Features::empty() };
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor {
            label: Some("cnerf"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| GpuError::Device { adapter: s.to_string(), err: e.to_string() })?;
        let max_binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let profile = std::env::var("CNERF_WGPU_PROFILE").is_ok_and(|v| v == "1").then(|| Mutex::new(HashMap::new()));
        Ok(Self { device, queue, adapter: AdapterSummary { float_atomics, ..s }, float_atomics, max_binding, pipelines: Mutex::new(HashMap::new()), profile })
    }

    /// The compiled pipeline of a kernel (auto layout, group 0).
    pub fn pipeline(&self, k: Kernel) -> wgpu::ComputePipeline {
        let mut map = self.pipelines.lock().expect("pipeline cache");
        map.entry(k)
            .or_insert_with(|| {
                let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(k.file()), source: wgpu::ShaderSource::Wgsl(compose(k).into()) });
                self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(k.file()),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .clone()
    }

    /// Compile every pipeline this device uses now (benchmarks keep compilation out of timings).
    pub fn precompile(&self) {
        for k in Kernel::ALL {
            let unused = (k == Kernel::ScatterAddNative && !self.float_atomics) || (k == Kernel::ScatterAddCas && self.float_atomics);
            if !unused {
                self.pipeline(k);
            }
        }
    }

    /// The scatter kernel this device uses.
    pub fn scatter_kernel(&self) -> Kernel {
        if self.float_atomics { Kernel::ScatterAddNative } else { Kernel::ScatterAddCas }
    }

    /// A storage buffer holding `data` (at least 16 bytes).
    pub fn buffer_init<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.len() < 16 {
            let mut padded = bytes.to_vec();
            padded.resize(16, 0);
            return self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: &padded, usage: storage_usage() });
        }
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: bytes, usage: storage_usage() })
    }

    /// A zeroed storage buffer of `bytes` bytes (at least 16), checked against the binding limit.
    pub fn buffer_zeroed(&self, label: &str, bytes: u64) -> Result<wgpu::Buffer, GpuError> {
        if bytes > self.max_binding {
            return Err(GpuError::TooLarge { what: label.into(), bytes, limit: self.max_binding });
        }
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: bytes.max(16).next_multiple_of(4), usage: storage_usage(), mapped_at_creation: false }))
    }

    fn uniform(&self, p: &GpuParams) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some("params"), contents: bytemuck::bytes_of(p), usage: wgpu::BufferUsages::UNIFORM })
    }

    /// Record one dispatch of `k` over `items` invocations (`per_group` per workgroup) with the
    /// uniform block `p` at binding 0 and `bufs` at their bindings.
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, k: Kernel, p: &GpuParams, bufs: &[(u32, &wgpu::Buffer)], groups: u32) {
        if groups == 0 {
            return;
        }
        let pipe = self.pipeline(k);
        let ubuf = self.uniform(p);
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: ubuf.as_entire_binding() }];
        entries.extend(bufs.iter().map(|(b, buf)| wgpu::BindGroupEntry { binding: *b, resource: buf.as_entire_binding() }));
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(k.file()), layout: &pipe.get_bind_group_layout(0), entries: &entries });
        let record = |enc: &mut wgpu::CommandEncoder| {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(k.file()), timestamp_writes: None });
            pass.set_pipeline(&pipe);
            pass.set_bind_group(0, &bg, &[]);
            let x = groups.min(65535);
            pass.dispatch_workgroups(x, groups.div_ceil(x), 1);
        };
        match &self.profile {
            None => record(enc),
            Some(prof) => {
                // alone and timed (the caller's encoder holds only dispatches, so order is kept)
                let mut own = self.encoder();
                record(&mut own);
                let t = std::time::Instant::now();
                self.submit(own);
                let _ = self.device.poll(wgpu::PollType::Wait { submission_index: None, timeout: None });
                let mut m = prof.lock().expect("profile");
                let e = m.entry(k).or_insert((0.0, 0));
                e.0 += t.elapsed().as_secs_f64();
                e.1 += 1;
            }
        }
    }

    /// Per-kernel time under `CNERF_WGPU_PROFILE=1`, slowest first.
    pub fn profile_report(&self) -> Option<String> {
        let m = self.profile.as_ref()?.lock().expect("profile");
        let mut v: Vec<_> = m.iter().map(|(k, (t, n))| (*t, *n, k.file())).collect();
        v.sort_by(|a, b| b.0.total_cmp(&a.0));
        let total: f64 = v.iter().map(|x| x.0).sum();
        let mut s = format!("wgpu kernel time ({total:.2} s in dispatches):\n");
        for (t, n, f) in v {
            s.push_str(&format!("  {f:<26} {t:8.3} s  {:5.1}%  {n} dispatches\n", 100.0 * t / total.max(1e-12)));
        }
        Some(s)
    }

    pub fn encoder(&self) -> wgpu::CommandEncoder {
        self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("cnerf") })
    }

    pub fn submit(&self, enc: wgpu::CommandEncoder) {
        self.queue.submit([enc.finish()]);
    }

    /// Copy `len` values of `buf` back to the host (blocks until the GPU is done).
    pub fn read<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, len: usize) -> Result<Vec<T>, GpuError> {
        self.read_at(buf, 0, len)
    }

    /// Copy `len` values of `buf` from value index `at` on back to the host.
    pub fn read_at<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, at: usize, len: usize) -> Result<Vec<T>, GpuError> {
        let bytes = (len * std::mem::size_of::<T>()) as u64;
        let from = (at * std::mem::size_of::<T>()) as u64;
        if bytes == 0 {
            return Ok(vec![]);
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor { label: Some("readback"), size: bytes.next_multiple_of(4), usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false });
        let mut enc = self.encoder();
        enc.copy_buffer_to_buffer(buf, from, &staging, 0, bytes.next_multiple_of(4));
        self.submit(enc);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::Wait { submission_index: None, timeout: None }).map_err(|e| GpuError::Wgpu(e.to_string()))?;
        rx.recv().map_err(|e| GpuError::Wgpu(e.to_string()))?.map_err(|e| GpuError::Wgpu(e.to_string()))?;
        let view = staging.get_mapped_range(..).map_err(|e| GpuError::Wgpu(format!("{e:?}")))?;
        let out = bytemuck::cast_slice::<u8, T>(&view[..bytes as usize]).to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }

    /// Overwrite a buffer's start with `data`.
    pub fn write<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, data: &[T]) {
        self.queue.write_buffer(buf, 0, bytemuck::cast_slice(data));
    }
}

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST
}

/// Workgroups for `items` invocations of `per_group`.
pub fn groups(items: usize, per_group: u32) -> u32 {
    items.div_ceil(per_group as usize) as u32
}

/// A second test context that scatters with the CAS loop (`None` as for [`test_context`]).
pub fn test_context_cas(test: &str) -> Option<Arc<GpuContext>> {
    static CTX: OnceLock<Result<Arc<GpuContext>, String>> = OnceLock::new();
    test_context(test)?;
    match CTX.get_or_init(|| GpuContext::open(AdapterPick::Any, false).map(Arc::new).map_err(|e| e.to_string())) {
        Ok(c) => Some(c.clone()),
        Err(e) => panic!("{test}: a second device failed to open: {e}"),
    }
}

/// A context shared by the tests of one process (any adapter, software included). Prints a
/// visible `SKIPPED` line and returns `None` when there is no adapter; panics instead when
/// `CNERF_REQUIRE_GPU=1`.
pub fn test_context(test: &str) -> Option<Arc<GpuContext>> {
    static CTX: OnceLock<Result<Arc<GpuContext>, String>> = OnceLock::new();
    let c = CTX.get_or_init(|| GpuContext::new(AdapterPick::Any).map(Arc::new).map_err(|e| e.to_string()));
    match c {
        Ok(c) => Some(c.clone()),
        Err(e) => {
            if std::env::var("CNERF_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("{test}: CNERF_REQUIRE_GPU=1 but no wgpu device: {e}");
            }
            eprintln!("SKIPPED {test}: no wgpu adapter ({e})");
            println!("SKIPPED {test}: no wgpu adapter");
            None
        }
    }
}
