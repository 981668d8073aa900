//! The `fastlewm._fastlewm` extension module: the Rust core of the `fastlewm` Python package
//! (world models on the fused CPU engine or burn, the CEM planner, the environments and the
//! dataset reader). The public API is the Python layer in `python/fastlewm`; docs/python.md.

mod dataset;
mod env;
mod errors;
mod model;

use pyo3::prelude::*;

/// The engine's kernel level on this CPU (`avx512`, `avx2`, `portable`; FASTLEWM_ISA forces one).
#[pyfunction]
fn kernels() -> PyResult<String> {
    fastlewm_engine::cpu::requested()
        .map(|i| i.name().to_string())
        .map_err(errors::value_error)
}

/// The environments the registry knows, by name.
#[pyfunction]
fn env_names() -> Vec<&'static str> {
    fastlewm_env::ENV_NAMES.to_vec()
}

#[pymodule]
fn _fastlewm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::Model>()?;
    m.add_class::<env::Env>()?;
    m.add_class::<dataset::Dataset>()?;
    m.add_class::<dataset::Clips>()?;
    m.add_function(wrap_pyfunction!(kernels, m)?)?;
    m.add_function(wrap_pyfunction!(env_names, m)?)?;
    m.add("FastlewmError", m.py().get_type::<errors::FastlewmError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
