//! The only FFI layer: numpy <-> Rust conversion, shape checks, GIL release and
//! the mapping of `CoreError` to Python exceptions. No physics lives here.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOverflowError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::allocate::{self as alloc, Allocation, AllocationOptions, WarmStart};
use crate::antenna;
use crate::channel::LinkSet;
use crate::error::CoreError;
use crate::geometry::Topology;
use crate::outage::{self as mc, Job, McOptions, OutageEstimate};
use crate::quadrature::{self as quad, QuadratureEstimate, QuadratureOptions};
use crate::scenario::{Geometry, Scenario};

fn to_py(e: CoreError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn shape_str(shape: &[usize]) -> String {
    let inner: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
    if inner.len() == 1 {
        format!("({},)", inner[0])
    } else {
        format!("({})", inner.join(", "))
    }
}

fn vector(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<f64>> {
    if a.ndim() != 1 {
        return Err(to_py(CoreError::shape(field, shape_str(a.shape()), "a 1-D array")));
    }
    Ok(a.as_array().iter().copied().collect())
}

fn point3(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<[f64; 3]> {
    if a.shape() != [3] {
        return Err(to_py(CoreError::shape(field, shape_str(a.shape()), "(3,): x, y, z in m")));
    }
    let v = a.as_array();
    Ok([v[0], v[1], v[2]])
}

fn ground_points(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<[f64; 2]>> {
    let s = a.shape();
    if s.len() != 2 || s[1] != 2 {
        return Err(to_py(CoreError::shape(field, shape_str(s), "(M_s, 2): x, y in m")));
    }
    let v = a.as_array();
    Ok((0..s[0]).map(|i| [v[[i, 0]], v[[i, 1]]]).collect())
}

fn points3(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<[f64; 3]>> {
    let s = a.shape();
    if s.len() != 2 || s[1] != 3 {
        return Err(to_py(CoreError::shape(field, shape_str(s), "(K, 3): x, y, z in m")));
    }
    let v = a.as_array();
    Ok((0..s[0]).map(|i| [v[[i, 0]], v[[i, 1]], v[[i, 2]]]).collect())
}

/// A validated scenario, built once on the Python side and passed to every call.
#[pyclass(name = "CoreScenario", module = "thzcore._core", frozen)]
struct PyScenario {
    inner: Scenario,
}

#[pymethods]
impl PyScenario {
    #[new]
    #[pyo3(signature = (*, n_uav, n_sbs, pt_w, fc_hz, sigma_theta_deg, k_abs, bandwidth_hz,
        noise_figure_db, temperature_k, gamma_th_db, los_a, los_b, nlos_loss_db, p_out_th,
        area_m, h_min, h_max, v_max, a_max, dt, m_u, m_s_min, m_d_max, t_min, t_max))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_uav: Vec<i64>,
        n_sbs: Vec<i64>,
        pt_w: Vec<f64>,
        fc_hz: f64,
        sigma_theta_deg: f64,
        k_abs: f64,
        bandwidth_hz: f64,
        noise_figure_db: f64,
        temperature_k: f64,
        gamma_th_db: f64,
        los_a: f64,
        los_b: f64,
        nlos_loss_db: Option<f64>,
        p_out_th: f64,
        area_m: f64,
        h_min: f64,
        h_max: f64,
        v_max: f64,
        a_max: f64,
        dt: f64,
        m_u: i64,
        m_s_min: i64,
        m_d_max: i64,
        t_min: f64,
        t_max: f64,
    ) -> PyResult<Self> {
        let count = |field: &str, v: i64| -> PyResult<usize> {
            usize::try_from(v).map_err(|_| to_py(CoreError::out_of_range(field, v, "a non-negative integer")))
        };
        let elements = |field: &str, v: &[i64]| -> PyResult<Vec<u32>> {
            v.iter()
                .map(|&x| {
                    u32::try_from(x).map_err(|_| {
                        to_py(CoreError::out_of_range(
                            field,
                            x,
                            &format!("an integer in [1, {}]", antenna::MAX_ELEMENTS),
                        ))
                    })
                })
                .collect()
        };
        let inner = Scenario {
            n_uav: elements("n_uav", &n_uav)?,
            n_sbs: elements("n_sbs", &n_sbs)?,
            pt_w,
            fc_hz,
            sigma_theta_deg,
            k_abs,
            bandwidth_hz,
            noise_figure_db,
            temperature_k,
            gamma_th_db,
            los_a,
            los_b,
            nlos_loss_db,
            p_out_th,
            area_m,
            h_min,
            h_max,
            v_max,
            a_max,
            dt,
            m_u: count("m_u", m_u)?,
            m_s_min: count("m_s_min", m_s_min)?,
            m_d_max: count("m_d_max", m_d_max)?,
            t_min,
            t_max,
        };
        inner.validate().map_err(to_py)?;
        Ok(PyScenario { inner })
    }

    /// Thermal noise power, W.
    #[getter]
    fn noise_power_w(&self) -> f64 {
        self.inner.noise_power_w()
    }

    /// Carrier wavelength, m.
    #[getter]
    fn wavelength_m(&self) -> f64 {
        self.inner.wavelength()
    }
}

fn antennas_arg(antennas: Option<Vec<i64>>) -> PyResult<Option<Vec<usize>>> {
    antennas
        .map(|v| {
            v.into_iter()
                .map(|a| usize::try_from(a).map_err(|_| to_py(CoreError::out_of_range("antennas", a, "[0, m_u)"))))
                .collect()
        })
        .transpose()
}

/// A Python int argument: `Err(text)` holds one too large for i64, so that it is reported
/// as out of range (ValueError) like any other, not as pyo3's OverflowError.
struct Int(Result<i64, String>);

impl<'a, 'py> FromPyObject<'a, 'py> for Int {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match obj.extract::<i64>() {
            Ok(v) => Ok(Int(Ok(v))),
            Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => Ok(Int(Err(obj.to_string()))),
            Err(e) => Err(e),
        }
    }
}

/// Largest seed the core takes (seeds cross the FFI as non-negative i64).
const MAX_SEED: u64 = i64::MAX as u64;

fn samples_arg(samples: Int) -> PyResult<u64> {
    let allowed = || format!("[1, {}]", mc::MAX_SAMPLES);
    match samples.0 {
        Ok(v) => u64::try_from(v)
            .ok()
            .filter(|&s| (1..=mc::MAX_SAMPLES).contains(&s))
            .ok_or_else(|| to_py(CoreError::out_of_range("samples", v, &allowed()))),
        Err(text) => Err(to_py(CoreError::out_of_range("samples", text, &allowed()))),
    }
}

fn seed_arg(seed: Int) -> PyResult<u64> {
    let allowed = format!("[0, {MAX_SEED}]");
    match seed.0 {
        Ok(v) => u64::try_from(v).map_err(|_| to_py(CoreError::out_of_range("seed", v, &allowed))),
        Err(text) => Err(to_py(CoreError::out_of_range("seed", text, &allowed))),
    }
}

/// G0(N) by the exact lattice sum (cached).
#[pyfunction]
fn g0(n: i64) -> PyResult<f64> {
    Ok(antenna::g0(elements_arg(n)?))
}

fn elements_arg(n: i64) -> PyResult<u32> {
    u32::try_from(n)
        .ok()
        .filter(|&v| (1..=antenna::MAX_ELEMENTS).contains(&v))
        .ok_or_else(|| to_py(CoreError::out_of_range("n", n, &format!("an integer in [1, {}]", antenna::MAX_ELEMENTS))))
}

/// G0(N) by adaptive quadrature over the sphere: `(value, relative change of the last refinement)`.
#[pyfunction]
#[pyo3(signature = (n, rtol = 1e-12))]
fn g0_quadrature(py: Python<'_>, n: i64, rtol: f64) -> PyResult<(f64, f64)> {
    let n = elements_arg(n)?;
    if !(rtol.is_finite() && rtol > 0.0) {
        return Err(to_py(CoreError::out_of_range("rtol", rtol, "(0, inf)")));
    }
    Ok(py.detach(|| antenna::g0_quadrature(n, rtol)))
}

/// Normalised power pattern `G_a(N; psi_x, psi_y)` elementwise (equal shapes).
#[pyfunction]
fn array_gain<'py>(
    py: Python<'py>,
    n: i64,
    psi_x: PyReadonlyArrayDyn<'py, f64>,
    psi_y: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let n = elements_arg(n)?;
    if psi_x.shape() != psi_y.shape() {
        return Err(to_py(CoreError::shape("psi_y", shape_str(psi_y.shape()), &shape_str(psi_x.shape()))));
    }
    let shape = psi_x.shape().to_vec();
    let x: Vec<f64> = psi_x.as_array().iter().copied().collect();
    let y: Vec<f64> = psi_y.as_array().iter().copied().collect();
    crate::error::ensure_finite("psi_x", &x).map_err(to_py)?;
    crate::error::ensure_finite("psi_y", &y).map_err(to_py)?;
    let out: Vec<f64> = py.detach(|| x.iter().zip(&y).map(|(&a, &b)| antenna::power_pattern(n, a, b)).collect());
    PyArray1::from_vec(py, out).reshape(shape)
}

fn topology(uav: &PyReadonlyArrayDyn<'_, f64>, sbs: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Topology> {
    Topology::new(point3("uav", uav)?, ground_points("sbs", sbs)?).map_err(to_py)
}

fn square<'py>(py: Python<'py>, v: Vec<f64>, m: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, v).reshape(vec![m, m])
}

/// The paper's spatial angles and the exact 3-D link separations, radians.
#[pyfunction]
fn spatial_angles<'py>(
    py: Python<'py>,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let topo = topology(&uav, &sbs)?;
    let m = topo.len();
    let (tx, ty) = topo.paper_angles();
    let d = PyDict::new(py);
    d.set_item("theta_x", square(py, tx, m)?)?;
    d.set_item("theta_y", square(py, ty, m)?)?;
    d.set_item("separation", square(py, topo.separation_angles(), m)?)?;
    d.set_item("elevation_deg", PyArray1::from_vec(py, topo.elevations_deg()))?;
    Ok(d)
}

/// Distances, elevations, LoS probabilities, path gains, received power and SNR without fluctuation.
#[pyfunction]
#[pyo3(signature = (scenario, uav, sbs, antennas = None))]
fn link_budget<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    antennas: Option<Vec<i64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let topo = topology(&uav, &sbs)?;
    let antennas = antennas_arg(antennas)?;
    let links = LinkSet::new(&scenario.inner, &topo, antennas.as_deref(), Geometry::Exact3d).map_err(to_py)?;
    let b = links.budget;
    let d = PyDict::new(py);
    d.set_item("distance_m", PyArray1::from_vec(py, b.distance_m))?;
    d.set_item("elevation_deg", PyArray1::from_vec(py, b.elevation_deg))?;
    d.set_item("p_los", PyArray1::from_vec(py, b.p_los))?;
    d.set_item("path_gain", PyArray1::from_vec(py, b.path_gain))?;
    d.set_item("rx_power_w", PyArray1::from_vec(py, b.rx_power_w))?;
    d.set_item("snr", PyArray1::from_vec(py, b.snr))?;
    Ok(d)
}

/// SINR of every link for given fluctuation angles (radians): `(samples, M_s)`.
#[pyfunction]
#[pyo3(signature = (scenario, uav, sbs, theta_x, theta_y, geometry = "exact3d", los = true, antennas = None))]
#[allow(clippy::too_many_arguments)]
fn sinr<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    theta_x: PyReadonlyArrayDyn<'py, f64>,
    theta_y: PyReadonlyArrayDyn<'py, f64>,
    geometry: &str,
    los: bool,
    antennas: Option<Vec<i64>>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let topo = topology(&uav, &sbs)?;
    let geometry = Geometry::parse(geometry).map_err(to_py)?;
    let antennas = antennas_arg(antennas)?;
    let tx = vector("theta_x", &theta_x)?;
    let ty = vector("theta_y", &theta_y)?;
    let links = LinkSet::new(&scenario.inner, &topo, antennas.as_deref(), geometry).map_err(to_py)?;
    let m = links.m;
    let n = tx.len();
    let out = py.detach(|| links.sinr(&tx, &ty, los)).map_err(to_py)?;
    PyArray1::from_vec(py, out).reshape(vec![n, m])
}

/// One independent topology from Python: `(uav, sbs, antennas)`.
type PyJob<'py> = (PyReadonlyArrayDyn<'py, f64>, PyReadonlyArrayDyn<'py, f64>, Option<Vec<i64>>);

fn jobs_arg(jobs: &[PyJob<'_>]) -> PyResult<Vec<Job>> {
    jobs.iter()
        .enumerate()
        .map(|(k, (u, s, a))| {
            let t = topology(u, s).map_err(|e| PyValueError::new_err(format!("jobs[{k}]: {e}")))?;
            Ok(Job { topology: t, antennas: antennas_arg(a.clone())? })
        })
        .collect()
}

fn mc_options(samples: Int, seed: Int, geometry: &str) -> PyResult<McOptions> {
    Ok(McOptions {
        samples: samples_arg(samples)?,
        seed: seed_arg(seed)?,
        geometry: Geometry::parse(geometry).map_err(to_py)?,
    })
}

fn estimate_dict<'py>(py: Python<'py>, e: OutageEstimate) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("per_link", PyArray1::from_vec(py, e.per_link))?;
    d.set_item("stderr", PyArray1::from_vec(py, e.stderr))?;
    d.set_item("outage_given_los", PyArray1::from_vec(py, e.outage_given_los))?;
    d.set_item("p_los", PyArray1::from_vec(py, e.p_los))?;
    d.set_item("samples", e.samples)?;
    Ok(d)
}

/// Monte Carlo outage of one topology.
#[pyfunction]
#[pyo3(signature = (scenario, uav, sbs, samples, seed, geometry = "exact3d", antennas = None))]
#[allow(clippy::too_many_arguments)]
fn outage<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    samples: Int,
    seed: Int,
    geometry: &str,
    antennas: Option<Vec<i64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let job = Job { topology: topology(&uav, &sbs)?, antennas: antennas_arg(antennas)? };
    let opts = mc_options(samples, seed, geometry)?;
    let sc = &scenario.inner;
    let est = py.detach(|| mc::outage(sc, &job, &opts)).map_err(to_py)?;
    estimate_dict(py, est)
}

/// Monte Carlo outage of K UAV positions over one SBS set, same draws at every
/// position: dict of `(K, M_s)` arrays.
#[pyfunction]
#[pyo3(signature = (scenario, uavs, sbs, samples, seed, geometry = "exact3d", antennas = None))]
#[allow(clippy::too_many_arguments)]
fn outage_positions<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uavs: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    samples: Int,
    seed: Int,
    geometry: &str,
    antennas: Option<Vec<i64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let positions = points3("uavs", &uavs)?;
    let ground = ground_points("sbs", &sbs)?;
    let antennas = antennas_arg(antennas)?;
    let jobs: Vec<Job> = positions
        .iter()
        .enumerate()
        .map(|(k, &p)| {
            Topology::new(p, ground.clone())
                .map(|t| Job { topology: t, antennas: antennas.clone() })
                .map_err(|e| to_py(CoreError::Invalid(format!("uavs[{k}]: {e}"))))
        })
        .collect::<PyResult<_>>()?;
    let opts = mc_options(samples, seed, geometry)?;
    let sc = &scenario.inner;
    let ests = py.detach(|| mc::outage_batch(sc, &jobs, &opts)).map_err(to_py)?;
    let (k, m) = (ests.len(), ground.len());
    let stack = |f: &dyn Fn(&OutageEstimate) -> &Vec<f64>| -> Vec<f64> {
        ests.iter().flat_map(|e| f(e).iter().copied()).collect()
    };
    let d = PyDict::new(py);
    d.set_item("per_link", PyArray1::from_vec(py, stack(&|e| &e.per_link)).reshape(vec![k, m])?)?;
    d.set_item("stderr", PyArray1::from_vec(py, stack(&|e| &e.stderr)).reshape(vec![k, m])?)?;
    d.set_item("outage_given_los", PyArray1::from_vec(py, stack(&|e| &e.outage_given_los)).reshape(vec![k, m])?)?;
    d.set_item("p_los", PyArray1::from_vec(py, stack(&|e| &e.p_los)).reshape(vec![k, m])?)?;
    d.set_item("samples", opts.samples)?;
    Ok(d)
}

/// Monte Carlo outage of independent topologies (each its own UAV, SBSs and
/// antenna assignment) in one parallel call: a list of dicts.
#[pyfunction]
#[pyo3(signature = (scenario, jobs, samples, seed, geometry = "exact3d"))]
fn outage_jobs<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    jobs: Vec<PyJob<'py>>,
    samples: Int,
    seed: Int,
    geometry: &str,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let jobs = jobs_arg(&jobs)?;
    let opts = mc_options(samples, seed, geometry)?;
    let sc = &scenario.inner;
    let ests = py.detach(|| mc::outage_batch(sc, &jobs, &opts)).map_err(to_py)?;
    ests.into_iter().map(|e| estimate_dict(py, e)).collect()
}

/// `None` for a tolerance or the level cap means the core's default (exported as `QUAD_DEFAULT_*`).
fn quadrature_options(
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
) -> PyResult<QuadratureOptions> {
    let (rtol, atol) = (rtol.unwrap_or(quad::DEFAULT_RTOL), atol.unwrap_or(quad::DEFAULT_ATOL));
    let max_levels = max_levels.unwrap_or(i64::from(quad::DEFAULT_MAX_LEVELS));
    let max_levels = u32::try_from(max_levels).map_err(|_| {
        to_py(CoreError::out_of_range("max_levels", max_levels, &format!("an integer in [2, {}]", quad::MAX_LEVELS)))
    })?;
    let opts = QuadratureOptions { geometry: Geometry::parse(geometry).map_err(to_py)?, rtol, atol, max_levels };
    opts.validate().map_err(to_py)?;
    Ok(opts)
}

fn quadrature_dict<'py>(py: Python<'py>, q: QuadratureEstimate) -> PyResult<Bound<'py, PyDict>> {
    let d = estimate_dict(py, q.estimate)?;
    d.set_item("error_given_los", PyArray1::from_vec(py, q.error_given_los))?;
    d.set_item("outage_given_nlos", PyArray1::from_vec(py, q.outage_given_nlos))?;
    d.set_item("error_given_nlos", PyArray1::from_vec(py, q.error_given_nlos))?;
    d.set_item("levels", q.levels)?;
    d.set_item("directions", q.directions)?;
    d.set_item("scan_step_rad", q.scan_step_rad)?;
    d.set_item("r_max_rad", q.r_max_rad)?;
    d.set_item("converged", q.converged)?;
    Ok(d)
}

/// Deterministic outage of one topology by polar quadrature over the fluctuation.
#[pyfunction]
#[pyo3(signature = (scenario, uav, sbs, geometry = "exact3d", antennas = None,
    rtol = None, atol = None, max_levels = None))]
#[allow(clippy::too_many_arguments)]
fn outage_quadrature<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    geometry: &str,
    antennas: Option<Vec<i64>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    let job = Job { topology: topology(&uav, &sbs)?, antennas: antennas_arg(antennas)? };
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let sc = &scenario.inner;
    let est = py.detach(|| quad::outage_quadrature(sc, &job, &opts)).map_err(to_py)?;
    quadrature_dict(py, est)
}

/// Quadrature outage of independent topologies in one parallel call: a list of dicts.
/// `jobs` entries are `(uav, sbs, antennas or None)`.
#[pyfunction]
#[pyo3(signature = (scenario, jobs, geometry = "exact3d",
    rtol = None, atol = None, max_levels = None))]
fn outage_quadrature_jobs<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    jobs: Vec<PyJob<'py>>,
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let jobs = jobs_arg(&jobs)?;
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let sc = &scenario.inner;
    let ests = py.detach(|| quad::outage_quadrature_batch(sc, &jobs, &opts)).map_err(to_py)?;
    ests.into_iter().map(|e| quadrature_dict(py, e)).collect()
}

/// Quadrature outage of K UAV positions over one SBS set, each refined on its own:
/// dict of `(K, M_s)` arrays, `(K,)` arrays `converged`, `levels`, `directions`, and
/// `samples` (the total).
#[pyfunction]
#[pyo3(signature = (scenario, uavs, sbs, geometry = "exact3d", antennas = None,
    rtol = None, atol = None, max_levels = None))]
#[allow(clippy::too_many_arguments)]
fn outage_quadrature_positions<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uavs: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    geometry: &str,
    antennas: Option<Vec<i64>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    let positions = points3("uavs", &uavs)?;
    let ground = ground_points("sbs", &sbs)?;
    let antennas = antennas_arg(antennas)?;
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let sc = &scenario.inner;
    let ests = py
        .detach(|| quad::outage_quadrature_positions(sc, &positions, &ground, antennas.as_deref(), &opts))
        .map_err(to_py)?;
    let (k, m) = (ests.len(), ground.len());
    let stack = |f: &dyn Fn(&QuadratureEstimate) -> &Vec<f64>| -> Vec<f64> {
        ests.iter().flat_map(|e| f(e).iter().copied()).collect()
    };
    let d = PyDict::new(py);
    let table = |v: Vec<f64>| PyArray1::from_vec(py, v).reshape(vec![k, m]);
    d.set_item("per_link", table(stack(&|e| &e.estimate.per_link))?)?;
    d.set_item("stderr", table(stack(&|e| &e.estimate.stderr))?)?;
    d.set_item("outage_given_los", table(stack(&|e| &e.estimate.outage_given_los))?)?;
    d.set_item("p_los", table(stack(&|e| &e.estimate.p_los))?)?;
    d.set_item("error_given_los", table(stack(&|e| &e.error_given_los))?)?;
    d.set_item("outage_given_nlos", table(stack(&|e| &e.outage_given_nlos))?)?;
    d.set_item("error_given_nlos", table(stack(&|e| &e.error_given_nlos))?)?;
    d.set_item("samples", ests.iter().map(|e| e.estimate.samples).sum::<u64>())?;
    d.set_item("converged", PyArray1::from_vec(py, ests.iter().map(|e| e.converged).collect::<Vec<bool>>()))?;
    d.set_item("levels", PyArray1::from_vec(py, ests.iter().map(|e| e.levels).collect::<Vec<u32>>()))?;
    d.set_item("directions", PyArray1::from_vec(py, ests.iter().map(|e| e.directions as u64).collect::<Vec<u64>>()))?;
    Ok(d)
}

/// An integer list as array sizes, each in [1, 512] (else a ValueError naming `field`).
fn sizes_arg(field: &str, values: &[i64]) -> PyResult<Vec<u32>> {
    values
        .iter()
        .map(|&v| {
            u32::try_from(v).ok().filter(|s| (1..=antenna::MAX_ELEMENTS).contains(s)).ok_or_else(|| {
                to_py(CoreError::out_of_range(field, v, &format!("integers in [1, {}]", antenna::MAX_ELEMENTS)))
            })
        })
        .collect()
}

/// The allocation options, validated (see `AllocationOptions`).
#[allow(clippy::too_many_arguments)]
fn allocation_options(
    power: bool,
    size: bool,
    sizes: Option<Vec<i64>>,
    total_power_w: Option<f64>,
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
    tol: Option<f64>,
    max_evaluations: Option<i64>,
    least_power: bool,
    start_pt_w: Option<Vec<f64>>,
    start_n_uav: Option<Vec<i64>>,
    start_jacobian: Option<Vec<f64>>,
    size_window: Option<i64>,
) -> PyResult<AllocationOptions> {
    // the allocation's own default tolerance (the quadrature's default is tighter)
    let quadrature = quadrature_options(geometry, Some(rtol.unwrap_or(alloc::DEFAULT_RTOL)), atol, max_levels)?;
    let tol = tol.unwrap_or(alloc::DEFAULT_TOL);
    let max_evaluations = max_evaluations.unwrap_or(i64::from(alloc::DEFAULT_MAX_EVALUATIONS));
    let mut opts = AllocationOptions::new(quadrature.geometry);
    opts.quadrature = quadrature;
    opts.power = power;
    opts.size = size;
    if let Some(s) = sizes {
        opts.sizes = sizes_arg("sizes", &s)?;
    }
    opts.total_power_w = total_power_w;
    opts.tol = tol;
    opts.max_evaluations = u32::try_from(max_evaluations).map_err(|_| {
        to_py(CoreError::out_of_range(
            "max_evaluations",
            max_evaluations,
            &format!("an integer in [1, {}]", alloc::MAX_EVALUATIONS),
        ))
    })?;
    opts.least_power = least_power;
    opts.size_window = size_window
        .map(|w| usize::try_from(w).map_err(|_| to_py(CoreError::out_of_range("size_window", w, "None or [0, 512]"))))
        .transpose()?;
    if start_pt_w.is_some() || start_n_uav.is_some() || start_jacobian.is_some() {
        opts.start = Some(WarmStart {
            pt_w: start_pt_w,
            n_uav: start_n_uav.map(|n| sizes_arg("start.n_uav", &n)).transpose()?,
            jacobian: start_jacobian,
        });
    }
    opts.validate().map_err(to_py)?;
    Ok(opts)
}

fn allocation_dict<'py>(py: Python<'py>, a: Allocation) -> PyResult<Bound<'py, PyDict>> {
    let m = a.antennas.len();
    let d = PyDict::new(py);
    let gap = a.gap();
    d.set_item("antennas", a.antennas)?;
    d.set_item("pt_w", PyArray1::from_vec(py, a.pt_w))?;
    d.set_item("n_uav", a.n_uav)?;
    d.set_item("p_max_w", PyArray1::from_vec(py, a.p_max_w))?;
    d.set_item("before", quadrature_dict(py, a.before)?)?;
    d.set_item("after", quadrature_dict(py, a.after)?)?;
    d.set_item("lower_bound", a.lower_bound)?;
    d.set_item("power_lower_bound", a.power_lower_bound)?;
    d.set_item("gap", gap)?;
    d.set_item("certified", a.certified)?;
    d.set_item("stop", a.stop.name())?;
    d.set_item("evaluations", a.evaluations)?;
    d.set_item("link_evaluations", a.link_evaluations)?;
    d.set_item("unconverged_evaluations", a.unconverged_evaluations)?;
    d.set_item("history", PyArray1::from_vec(py, a.history))?;
    d.set_item("jacobian", PyArray1::from_vec(py, a.jacobian).reshape(vec![m, m])?)?;
    let ns = a.sizes.len();
    let rows = if a.isolated.is_empty() { 0 } else { m };
    d.set_item("isolated", PyArray1::from_vec(py, a.isolated).reshape(vec![rows, if rows == 0 { 0 } else { ns }])?)?;
    d.set_item("sizes", a.sizes)?;
    d.set_item("floor", PyArray1::from_vec(py, a.floor))?;
    Ok(d)
}

/// Per-antenna power and array-size allocation of one topology (`rust/allocate.rs`).
#[pyfunction]
#[pyo3(signature = (scenario, uav, sbs, antennas = None, power = true, size = true, sizes = None,
    total_power_w = None, geometry = "exact3d", rtol = None, atol = None, max_levels = None, tol = None,
    max_evaluations = None, least_power = true, start_pt_w = None,
    start_n_uav = None, start_jacobian = None, size_window = None))]
#[allow(clippy::too_many_arguments)]
fn allocate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    uav: PyReadonlyArrayDyn<'py, f64>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    antennas: Option<Vec<i64>>,
    power: bool,
    size: bool,
    sizes: Option<Vec<i64>>,
    total_power_w: Option<f64>,
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
    tol: Option<f64>,
    max_evaluations: Option<i64>,
    least_power: bool,
    start_pt_w: Option<Vec<f64>>,
    start_n_uav: Option<Vec<i64>>,
    start_jacobian: Option<Vec<f64>>,
    size_window: Option<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    let job = Job { topology: topology(&uav, &sbs)?, antennas: antennas_arg(antennas)? };
    let opts = allocation_options(
        power,
        size,
        sizes,
        total_power_w,
        geometry,
        rtol,
        atol,
        max_levels,
        tol,
        max_evaluations,
        least_power,
        start_pt_w,
        start_n_uav,
        start_jacobian,
        size_window,
    )?;
    let sc = &scenario.inner;
    let a = py.detach(|| alloc::allocate(sc, &job, &opts)).map_err(to_py)?;
    allocation_dict(py, a)
}

/// A warm start from Python: `(pt_w, n_uav, jacobian)`, each entry optional.
type PyStart = (Option<Vec<f64>>, Option<Vec<i64>>, Option<Vec<f64>>);

/// Allocations of independent topologies in one parallel call (same options for all): a list of dicts.
/// `jobs` entries are `(uav, sbs, antennas or None)`; `starts`, if given, one warm start (or None) per
/// job, with `size_window` applied to the jobs that have one.
#[pyfunction]
#[pyo3(signature = (scenario, jobs, power = true, size = true, sizes = None, total_power_w = None,
    geometry = "exact3d", rtol = None, atol = None, max_levels = None, tol = None, max_evaluations = None,
    least_power = true, starts = None, size_window = None))]
#[allow(clippy::too_many_arguments)]
fn allocate_jobs<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    jobs: Vec<PyJob<'py>>,
    power: bool,
    size: bool,
    sizes: Option<Vec<i64>>,
    total_power_w: Option<f64>,
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
    tol: Option<f64>,
    max_evaluations: Option<i64>,
    least_power: bool,
    starts: Option<Vec<Option<PyStart>>>,
    size_window: Option<i64>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let jobs = jobs_arg(&jobs)?;
    let options = |start: Option<PyStart>| {
        let (pt, n, jac) = start.unwrap_or((None, None, None));
        let window = if pt.is_some() || n.is_some() || jac.is_some() { size_window } else { None };
        allocation_options(
            power,
            size,
            sizes.clone(),
            total_power_w,
            geometry,
            rtol,
            atol,
            max_levels,
            tol,
            max_evaluations,
            least_power,
            pt,
            n,
            jac,
            window,
        )
    };
    let sc = &scenario.inner;
    let out = match starts {
        None => {
            let opts = options(None)?;
            py.detach(|| alloc::allocate_batch(sc, &jobs, &opts))
        }
        Some(starts) => {
            if starts.len() != jobs.len() {
                return Err(to_py(CoreError::shape(
                    "starts",
                    format!("({},)", starts.len()),
                    &format!("({},): one per job", jobs.len()),
                )));
            }
            let each: Vec<(Job, AllocationOptions)> =
                jobs.into_iter().zip(starts).map(|(j, s)| options(s).map(|o| (j, o))).collect::<PyResult<_>>()?;
            py.detach(|| alloc::allocate_each(sc, &each))
        }
    }
    .map_err(to_py)?;
    out.into_iter().map(|a| allocation_dict(py, a)).collect()
}

/// `(theta_x, theta_y)` arrays, radians.
type AnglePair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// The fluctuation draws `outage` uses for a seed: `(theta_x, theta_y)` in radians.
#[pyfunction]
fn fluctuation_samples<'py>(py: Python<'py>, sigma_rad: f64, samples: Int, seed: Int) -> PyResult<AnglePair<'py>> {
    if !(sigma_rad.is_finite() && sigma_rad >= 0.0) {
        return Err(to_py(CoreError::out_of_range("sigma_rad", sigma_rad, "[0, inf)")));
    }
    let (samples, seed) = (samples_arg(samples)?, seed_arg(seed)?);
    let (tx, ty) = py.detach(|| mc::fluctuation_samples(sigma_rad, seed, samples));
    Ok((PyArray1::from_vec(py, tx), PyArray1::from_vec(py, ty)))
}

/// `Scenario::default()` as a dict of Python values (per-antenna fields as one value:
/// the default gives every antenna the same), the defaults of `thzcore.Scenario`.
fn scenario_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    // Destructured, so a new Scenario field fails to compile here until it is exported.
    let Scenario {
        n_uav,
        n_sbs,
        pt_w,
        fc_hz,
        sigma_theta_deg,
        k_abs,
        bandwidth_hz,
        noise_figure_db,
        temperature_k,
        gamma_th_db,
        los_a,
        los_b,
        nlos_loss_db,
        p_out_th,
        area_m,
        h_min,
        h_max,
        v_max,
        a_max,
        dt,
        m_u,
        m_s_min,
        m_d_max,
        t_min,
        t_max,
    } = Scenario::default();
    let d = PyDict::new(py);
    d.set_item("n_uav", n_uav[0])?;
    d.set_item("n_sbs", n_sbs[0])?;
    d.set_item("pt_w", pt_w[0])?;
    d.set_item("fc_hz", fc_hz)?;
    d.set_item("sigma_theta_deg", sigma_theta_deg)?;
    d.set_item("k_abs", k_abs)?;
    d.set_item("bandwidth_hz", bandwidth_hz)?;
    d.set_item("noise_figure_db", noise_figure_db)?;
    d.set_item("temperature_k", temperature_k)?;
    d.set_item("gamma_th_db", gamma_th_db)?;
    d.set_item("los_a", los_a)?;
    d.set_item("los_b", los_b)?;
    d.set_item("nlos_loss_db", nlos_loss_db)?;
    d.set_item("p_out_th", p_out_th)?;
    d.set_item("area_m", area_m)?;
    d.set_item("h_min", h_min)?;
    d.set_item("h_max", h_max)?;
    d.set_item("v_max", v_max)?;
    d.set_item("a_max", a_max)?;
    d.set_item("dt", dt)?;
    d.set_item("m_u", m_u)?;
    d.set_item("m_s_min", m_s_min)?;
    d.set_item("m_d_max", m_d_max)?;
    d.set_item("t_min", t_min)?;
    d.set_item("t_max", t_max)?;
    Ok(d)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_function(wrap_pyfunction!(g0, m)?)?;
    m.add_function(wrap_pyfunction!(g0_quadrature, m)?)?;
    m.add_function(wrap_pyfunction!(array_gain, m)?)?;
    m.add_function(wrap_pyfunction!(spatial_angles, m)?)?;
    m.add_function(wrap_pyfunction!(link_budget, m)?)?;
    m.add_function(wrap_pyfunction!(sinr, m)?)?;
    m.add_function(wrap_pyfunction!(outage, m)?)?;
    m.add_function(wrap_pyfunction!(outage_positions, m)?)?;
    m.add_function(wrap_pyfunction!(outage_jobs, m)?)?;
    m.add_function(wrap_pyfunction!(fluctuation_samples, m)?)?;
    m.add_function(wrap_pyfunction!(outage_quadrature, m)?)?;
    m.add_function(wrap_pyfunction!(outage_quadrature_jobs, m)?)?;
    m.add_function(wrap_pyfunction!(outage_quadrature_positions, m)?)?;
    m.add("QUAD_DEFAULT_RTOL", quad::DEFAULT_RTOL)?;
    m.add("QUAD_DEFAULT_ATOL", quad::DEFAULT_ATOL)?;
    m.add("QUAD_DEFAULT_MAX_LEVELS", quad::DEFAULT_MAX_LEVELS)?;
    m.add_function(wrap_pyfunction!(allocate, m)?)?;
    m.add_function(wrap_pyfunction!(allocate_jobs, m)?)?;
    m.add("ALLOC_DEFAULT_SIZE_MIN", alloc::DEFAULT_SIZE_MIN)?;
    m.add("ALLOC_DEFAULT_SIZE_MAX", alloc::DEFAULT_SIZE_MAX)?;
    m.add("ALLOC_DEFAULT_TOL", alloc::DEFAULT_TOL)?;
    m.add("ALLOC_DEFAULT_RTOL", alloc::DEFAULT_RTOL)?;
    m.add("ALLOC_DEFAULT_MAX_EVALUATIONS", alloc::DEFAULT_MAX_EVALUATIONS)?;
    m.add("ALLOC_MAX_EVALUATIONS", alloc::MAX_EVALUATIONS)?;
    m.add("QUAD_MAX_LEVELS", quad::MAX_LEVELS)?;
    m.add("QUAD_MIN_ATOL", quad::MIN_ATOL)?;
    m.add("QUAD_MAX_TOL", quad::MAX_TOL)?;
    m.add("CHUNK", mc::CHUNK)?;
    m.add("MAX_SAMPLES", mc::MAX_SAMPLES)?;
    m.add("MAX_ELEMENTS", antenna::MAX_ELEMENTS)?;
    m.add("MAX_ANTENNAS", crate::scenario::MAX_ANTENNAS)?;
    m.add("MAX_SEED", MAX_SEED)?;
    m.add("GEOMETRIES", PyTuple::new(m.py(), [Geometry::Exact3d.name(), Geometry::Paper.name()])?)?;
    m.add("SCENARIO_DEFAULTS", scenario_defaults(m.py())?)?;
    Ok(())
}
