//! Where a model runs (`--device`): burn's flex backend on the CPU, or burn's wgpu backend
//! (Vulkan, Metal, DX12) on a GPU when the binary is built with the `wgpu` feature
//! (docs/gpu.md). The model code is the same on every device; only this choice differs.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use burn::prelude::Device;

/// A `--device` value: `cpu`, `wgpu` (the adapter wgpu prefers), `wgpu:N` (the N-th adapter of
/// [`adapters`]) or `auto` (the first GPU adapter, else the CPU).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum DeviceChoice {
    #[default]
    Cpu,
    /// `None`: wgpu's default adapter (a high-power GPU first; `CUBECL_WGPU_DEFAULT_DEVICE`
    /// overrides). `Some(n)`: the n-th of [`adapters`].
    Wgpu(Option<usize>),
    Auto,
}

impl std::str::FromStr for DeviceChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(DeviceChoice::Cpu),
            "wgpu" | "gpu" => Ok(DeviceChoice::Wgpu(None)),
            "auto" => Ok(DeviceChoice::Auto),
            other => match other.strip_prefix("wgpu:") {
                Some(n) => n
                    .parse()
                    .map(|n| DeviceChoice::Wgpu(Some(n)))
                    .map_err(|_| format!("device {other:?}: the adapter index after `wgpu:` must be a number")),
                None => Err(format!("unknown device {other:?} (known: cpu, wgpu, wgpu:N, auto)")),
            },
        }
    }
}

impl std::fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceChoice::Cpu => f.write_str("cpu"),
            DeviceChoice::Wgpu(None) => f.write_str("wgpu"),
            DeviceChoice::Wgpu(Some(n)) => write!(f, "wgpu:{n}"),
            DeviceChoice::Auto => f.write_str("auto"),
        }
    }
}

/// An opened device and what it is, for logs and reports.
#[derive(Clone, Debug)]
pub struct ComputeDevice {
    /// The plain (non-autodiff) burn device.
    pub device: Device,
    /// What `--device` resolved to: `cpu` or `wgpu` (never `auto`).
    pub kind: DeviceChoice,
    /// E.g. `cpu (burn flex)` or `wgpu: NVIDIA H100 80GB HBM3 (Vulkan, discrete GPU)`.
    pub description: String,
}

impl ComputeDevice {
    /// The CPU (burn's flex backend).
    pub fn cpu() -> Self {
        ComputeDevice {
            device: Device::flex(),
            kind: DeviceChoice::Cpu,
            description: "cpu (burn flex)".into(),
        }
    }

    /// Whether this is the CPU (so the fused CPU engine applies).
    pub fn is_cpu(&self) -> bool {
        self.kind == DeviceChoice::Cpu
    }
}

/// One graphics adapter wgpu can reach.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Adapter {
    pub name: String,
    /// `Vulkan`, `Metal`, `Dx12`, `Gl`.
    pub api: String,
    /// `discrete GPU`, `integrated GPU`, `virtual GPU`, `software (CPU)`, `other`.
    pub class: &'static str,
    pub driver: String,
}

impl Adapter {
    /// A software rasteriser (lavapipe, llvmpipe, WARP): it runs burn's kernels but is no GPU.
    pub fn is_software(&self) -> bool {
        self.class == "software (CPU)"
    }
}

impl std::fmt::Display for Adapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}, {}", self.name, self.api, self.class)?;
        if !self.driver.is_empty() {
            write!(f, ", {}", self.driver)?;
        }
        f.write_str(")")
    }
}

/// The backends this binary was built with, for `--version` and `model-info`.
pub fn backends() -> &'static str {
    if cfg!(feature = "wgpu") {
        "cpu (burn flex), wgpu (burn wgpu: Vulkan, Metal, DX12)"
    } else {
        "cpu (burn flex); built without the `wgpu` feature, so no GPU backend"
    }
}

/// Opens `choice`, once per process: burn's wgpu runtime can be initialised only once per
/// adapter, so every later call for the same choice returns the device opened first.
pub fn open(choice: DeviceChoice) -> Result<ComputeDevice, String> {
    static OPENED: OnceLock<Mutex<HashMap<DeviceChoice, ComputeDevice>>> = OnceLock::new();
    let mut opened = OPENED
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(d) = opened.get(&choice) {
        return Ok(d.clone());
    }
    let device = match choice {
        DeviceChoice::Cpu => ComputeDevice::cpu(),
        DeviceChoice::Wgpu(index) => gpu::open(index)?,
        DeviceChoice::Auto => match adapters().iter().position(|a| !a.is_software()) {
            Some(n) => gpu::open(Some(n))?,
            None => ComputeDevice {
                description: "cpu (burn flex; --device auto found no GPU adapter)".into(),
                ..ComputeDevice::cpu()
            },
        },
    };
    opened.insert(choice, device.clone());
    Ok(device)
}

/// Every adapter wgpu reaches, GPUs first (discrete, integrated, virtual), then software ones;
/// `wgpu:N` indexes this list. Empty without the `wgpu` feature.
pub fn adapters() -> Vec<Adapter> {
    gpu::adapters()
}

#[cfg(feature = "wgpu")]
mod gpu {
    use burn::prelude::{Device, DeviceKind};
    use burn::tensor::wgpu::wgpu;

    use super::{Adapter, ComputeDevice, DeviceChoice};

    fn class(t: wgpu::DeviceType) -> (u8, &'static str) {
        match t {
            wgpu::DeviceType::DiscreteGpu => (0, "discrete GPU"),
            wgpu::DeviceType::IntegratedGpu => (1, "integrated GPU"),
            wgpu::DeviceType::VirtualGpu => (2, "virtual GPU"),
            wgpu::DeviceType::Other => (3, "other"),
            wgpu::DeviceType::Cpu => (4, "software (CPU)"),
        }
    }

    /// The adapters with the burn device kind that selects each (its index among its class).
    fn listed() -> Vec<(Adapter, DeviceKind)> {
        // Vulkan, Metal, DX12 (what burn runs on); not GL, whose EGL probe prints errors of its own.
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
        descriptor.backends = wgpu::Backends::PRIMARY;
        let instance = wgpu::Instance::new(descriptor);
        let mut infos: Vec<wgpu::AdapterInfo> = pollster_block(instance.enumerate_adapters(wgpu::Backends::PRIMARY))
            .into_iter()
            .map(|a| a.get_info())
            .collect();
        // One entry per adapter: Vulkan preferred where the same device shows on two APIs.
        infos.sort_by_key(|i| (class(i.device_type).0, i.backend != wgpu::Backend::Vulkan));
        let mut seen = std::collections::HashSet::new();
        infos.retain(|i| seen.insert((i.name.clone(), i.device, i.vendor)));
        let mut counts = [0usize; 5];
        infos
            .into_iter()
            .map(|i| {
                let (rank, label) = class(i.device_type);
                let n = counts[rank as usize];
                counts[rank as usize] += 1;
                let kind = match i.device_type {
                    wgpu::DeviceType::DiscreteGpu => DeviceKind::DiscreteGpu(n),
                    wgpu::DeviceType::IntegratedGpu => DeviceKind::IntegratedGpu(n),
                    wgpu::DeviceType::VirtualGpu => DeviceKind::VirtualGpu(n),
                    wgpu::DeviceType::Cpu => DeviceKind::Cpu,
                    wgpu::DeviceType::Other => DeviceKind::DefaultDevice,
                };
                let adapter = Adapter {
                    name: i.name,
                    api: format!("{:?}", i.backend),
                    class: label,
                    driver: [i.driver, i.driver_info]
                        .into_iter()
                        .filter(|s| !s.is_empty())
                        .collect::<Vec<_>>()
                        .join(" "),
                };
                (adapter, kind)
            })
            .collect()
    }

    /// Runs a future that is ready at once: wgpu's `enumerate_adapters` is one on native
    /// targets (it only awaits in a browser), so no executor is needed.
    fn pollster_block<T>(future: impl std::future::Future<Output = T>) -> T {
        let mut future = std::pin::pin!(future);
        let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
        loop {
            if let std::task::Poll::Ready(v) = future.as_mut().poll(&mut cx) {
                return v;
            }
            std::thread::yield_now();
        }
    }

    pub fn adapters() -> Vec<Adapter> {
        listed().into_iter().map(|(a, _)| a).collect()
    }

    pub fn open(index: Option<usize>) -> Result<ComputeDevice, String> {
        let list = listed();
        if list.is_empty() {
            return Err(
                "--device wgpu: no graphics adapter found (no Vulkan, Metal or DX12 driver; on Linux install the \
                 GPU's Vulkan driver, or Mesa's lavapipe: Debian `mesa-vulkan-drivers libvulkan1`)"
                    .into(),
            );
        }
        let (kind, description) = match index {
            None => (
                DeviceKind::DefaultDevice,
                format!("wgpu: {} (wgpu's default adapter)", list[0].0),
            ),
            Some(n) => {
                let Some((adapter, kind)) = list.get(n) else {
                    let names: Vec<String> = list.iter().enumerate().map(|(i, (a, _))| format!("{i}: {a}")).collect();
                    return Err(format!(
                        "--device wgpu:{n}: no such adapter; wgpu found {} ({})",
                        list.len(),
                        names.join("; ")
                    ));
                };
                (kind.clone(), format!("wgpu:{n}: {adapter}"))
            }
        };
        let device: Device = Device::wgpu_options()
            .device_kind(kind)
            .init()
            .map_err(|e| format!("--device {}: cannot open the adapter: {e}", DeviceChoice::Wgpu(index)))?;
        // What burn actually opened, in case its adapter order differs from this list's.
        let description = match device.identity() {
            Some(id) if !description.contains(&id.name) => format!("{description}; burn opened {}", id.name),
            _ => description,
        };
        Ok(ComputeDevice {
            device,
            kind: DeviceChoice::Wgpu(index),
            description,
        })
    }
}

#[cfg(not(feature = "wgpu"))]
mod gpu {
    use super::{Adapter, ComputeDevice, DeviceChoice};

    pub fn adapters() -> Vec<Adapter> {
        Vec::new()
    }

    pub fn open(index: Option<usize>) -> Result<ComputeDevice, String> {
        Err(format!(
            "--device {}: this fastlewm was built without the `wgpu` feature (rebuild with `cargo build --release \
             --features wgpu`; docs/gpu.md)",
            DeviceChoice::Wgpu(index)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_print_back() {
        for s in ["cpu", "wgpu", "wgpu:0", "wgpu:3", "auto"] {
            assert_eq!(s.parse::<DeviceChoice>().unwrap().to_string(), s);
        }
        assert_eq!("gpu".parse::<DeviceChoice>().unwrap(), DeviceChoice::Wgpu(None));
        assert!("cuda".parse::<DeviceChoice>().unwrap_err().contains("known: cpu, wgpu"));
        assert!(
            "wgpu:x"
                .parse::<DeviceChoice>()
                .unwrap_err()
                .contains("must be a number")
        );
    }

    #[test]
    fn cpu_opens_and_is_the_flex_device() {
        let d = open(DeviceChoice::Cpu).unwrap();
        assert!(d.is_cpu());
        assert_eq!(d.device, Device::flex());
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn wgpu_without_the_feature_is_one_clear_error() {
        let e = open(DeviceChoice::Wgpu(None)).unwrap_err();
        assert!(e.contains("built without the `wgpu` feature"), "{e}");
        assert!(adapters().is_empty());
    }
}
