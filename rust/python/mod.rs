//! The only FFI layer: numpy <-> Rust conversion, shape checks, GIL release and
//! the mapping of `CoreError` to Python exceptions. No physics lives here.
//!
//! Every long call runs through [`run`]: the work goes to the core's own fork-safe
//! thread pool (`crate::pool`) while the calling thread, holding the GIL only between
//! polls, checks for signals; Ctrl-C cancels the work (`crate::cancel`) and raises
//! KeyboardInterrupt within a poll interval and a chunk of work.

use std::borrow::Cow;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyOverflowError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rayon::prelude::*;

use crate::allocate::{self as alloc, Allocation, AllocationOptions, WarmStart};
use crate::antenna;
use crate::cancel::Cancel;
use crate::channel::LinkSet;
use crate::error::CoreError;
use crate::geometry::Topology;
use crate::hover_decision::{self, Search};
use crate::hover_value::{Dense, HoverValue, SnrModel};
use crate::memory;
use crate::outage::{self as mc, Job, McOptions, OutageEstimate};
use crate::quadrature::{self as quad, QuadratureEstimate, QuadratureOptions};
use crate::region::Region;
use crate::scenario::{Geometry, Scenario, MAX_ANTENNAS};

mod env;

/// How often the calling thread checks for signals while the core works.
const SIGNAL_POLL: Duration = Duration::from_millis(10);
/// Elementwise work (`sinr`, `array_gain`) is cut into chunks of this many items
/// (parallel, and a cancellation point between chunks).
const ELEMENT_CHUNK: usize = 1 << 14;

fn to_py(e: CoreError) -> PyErr {
    match e {
        CoreError::OutOfMemory { .. } => PyMemoryError::new_err(e.to_string()),
        e => PyValueError::new_err(e.to_string()),
    }
}

/// Runs `work` on the core's pool; this thread polls for signals every [`SIGNAL_POLL`]
/// with the GIL released in between. A signal handler's exception (KeyboardInterrupt
/// for Ctrl-C) cancels the work, waits for the workers to stop and is raised.
fn run<T: Send>(py: Python<'_>, work: impl FnOnce(&Cancel) -> crate::error::Result<T> + Send) -> PyResult<T> {
    let pool = crate::pool::current().map_err(to_py)?;
    let cancel = Cancel::new();
    let (tx, rx) = mpsc::channel();
    let outcome = pool.in_place_scope(|scope| {
        let token = &cancel;
        scope.spawn(move |_| {
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(token)));
            let _ = tx.send(result);
        });
        let mut rx = rx;
        loop {
            let (got, back) = py.detach(move || (rx.recv_timeout(SIGNAL_POLL), rx));
            rx = back;
            match got {
                Ok(result) => break Ok(result),
                Err(RecvTimeoutError::Timeout) => {
                    if let Err(signal) = py.check_signals() {
                        cancel.cancel();
                        py.detach(move || drop(rx.recv()));
                        break Err(signal);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => {
                    break Ok(Ok(Err(CoreError::Invalid("the core's worker ended without a result".into()))))
                }
            }
        }
    });
    match outcome {
        Ok(Ok(result)) => result.map_err(to_py),
        Ok(Err(panic)) => std::panic::resume_unwind(panic),
        Err(signal) => Err(signal),
    }
}

/// Runs `work` on this thread with the GIL released, in a [`Region`] of the core's pool:
/// this thread computes the call itself and the pool's workers help (see `region.rs`),
/// so it does not sleep through the call and wake up cold after it. Between chunks of
/// work it checks for signals every [`SIGNAL_POLL`] (taking the GIL for that); a signal
/// handler's exception (KeyboardInterrupt for Ctrl-C) cancels the work and is raised once
/// the work has stopped.
fn run_here<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(&Cancel, &Region<'_>) -> crate::error::Result<T> + Send,
) -> PyResult<T> {
    let pool = crate::pool::current().map_err(to_py)?;
    let cancel = Cancel::new();
    let signal: Mutex<Option<PyErr>> = Mutex::new(None);
    let result = py.detach(|| {
        let poll = || {
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                signal.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(e);
                cancel.cancel();
            }
        };
        let region = Region::new(pool).with_poll(&poll, SIGNAL_POLL);
        work(&cancel, &region)
    });
    match signal.into_inner().unwrap_or_else(|e| e.into_inner()) {
        Some(signal) => Err(signal),
        None => result.map_err(to_py),
    }
}

/// The quadrature of `jobs`: one job on this thread in a [`Region`] ([`run_here`]), more on
/// the pool ([`run`]), where whole jobs run side by side and a worker with none left takes
/// chunks of another's rounds (in step, a batch's rounds would wait for each other).
fn quadrature_jobs(
    py: Python<'_>,
    sc: &Scenario,
    jobs: &[Job],
    opts: &QuadratureOptions,
) -> PyResult<Vec<QuadratureEstimate>> {
    if jobs.len() == 1 {
        run_here(py, |c, r| quad::outage_quadrature_batch_in(sc, jobs, opts, c, r))
    } else {
        run(py, |c| quad::outage_quadrature_batch_with_cancel(sc, jobs, opts, c))
    }
}

fn shape_str(shape: &[usize]) -> String {
    let inner: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
    if inner.len() == 1 {
        format!("({},)", inner[0])
    } else {
        format!("({})", inner.join(", "))
    }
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

impl Int {
    /// The value, or ValueError (out of range, naming `field` and `allowed`) when it does
    /// not fit in 64 bits.
    fn value(self, field: &str, allowed: &str) -> PyResult<i64> {
        self.0.map_err(|text| to_py(CoreError::out_of_range(field, text, allowed)))
    }
}

/// Largest seed the core takes (seeds cross the FFI as non-negative i64).
const MAX_SEED: u64 = i64::MAX as u64;

/// A short list of integers (at most `max_len` entries, checked before anything is
/// converted), e.g. per-antenna values and antenna indices.
fn int_list(field: &str, obj: &Bound<'_, PyAny>, max_len: usize, allowed: &str) -> PyResult<Vec<i64>> {
    let len = obj.len()?;
    if len > max_len {
        return Err(to_py(CoreError::shape(field, format!("({len},)"), &format!("at most {max_len} entries"))));
    }
    (0..len).map(|k| obj.get_item(k)?.extract::<Int>()?.value(field, allowed)).collect()
}

/// A 1-D array as a slice: borrowed when contiguous, else a fallible copy.
fn vector<'a>(field: &str, a: &'a PyReadonlyArrayDyn<'_, f64>) -> PyResult<Cow<'a, [f64]>> {
    if a.ndim() != 1 {
        return Err(to_py(CoreError::shape(field, shape_str(a.shape()), "a 1-D array")));
    }
    flat(field, a)
}

/// Every element of an array in C order: borrowed when contiguous, else a fallible copy.
fn flat<'a>(field: &str, a: &'a PyReadonlyArrayDyn<'_, f64>) -> PyResult<Cow<'a, [f64]>> {
    if let Ok(s) = a.as_slice() {
        return Ok(Cow::Borrowed(s));
    }
    let mut v = memory::try_with_capacity(field, a.len()).map_err(to_py)?;
    v.extend(a.as_array().iter().copied());
    Ok(Cow::Owned(v))
}

fn point3(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<[f64; 3]> {
    if a.shape() != [3] {
        return Err(to_py(CoreError::shape(field, shape_str(a.shape()), "(3,): x, y, z in m")));
    }
    let v = a.as_array();
    Ok([v[0], v[1], v[2]])
}

/// `(M_s, 2)` ground points; more than `max_rows` rows is refused before any copy.
fn ground_points(field: &str, a: &PyReadonlyArrayDyn<'_, f64>, max_rows: Option<usize>) -> PyResult<Vec<[f64; 2]>> {
    let s = a.shape();
    if s.len() != 2 || s[1] != 2 {
        return Err(to_py(CoreError::shape(field, shape_str(s), "(M_s, 2): x, y in m")));
    }
    if let Some(max) = max_rows.filter(|&max| s[0] > max) {
        return Err(to_py(CoreError::out_of_range(
            "sbs (number of SBSs)",
            s[0],
            &format!("at most m_u = {max}: one UAV antenna per SBS"),
        )));
    }
    let v = a.as_array();
    let mut out = memory::try_with_capacity(field, s[0]).map_err(to_py)?;
    out.extend((0..s[0]).map(|i| [v[[i, 0]], v[[i, 1]]]));
    Ok(out)
}

fn points3(field: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<[f64; 3]>> {
    let s = a.shape();
    if s.len() != 2 || s[1] != 3 {
        return Err(to_py(CoreError::shape(field, shape_str(s), "(K, 3): x, y, z in m")));
    }
    let v = a.as_array();
    let mut out = memory::try_with_capacity(field, s[0]).map_err(to_py)?;
    out.extend((0..s[0]).map(|i| [v[[i, 0]], v[[i, 1]], v[[i, 2]]]));
    Ok(out)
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
        n_uav: &Bound<'_, PyAny>,
        n_sbs: &Bound<'_, PyAny>,
        pt_w: &Bound<'_, PyAny>,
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
        m_u: Int,
        m_s_min: Int,
        m_d_max: Int,
        t_min: f64,
        t_max: f64,
    ) -> PyResult<Self> {
        // (the core's own checks give the ranges; these only catch what does not fit in 64 bits)
        let count = |field: &str, n: Int, allowed: &str| -> PyResult<usize> {
            let v = n.value(field, allowed)?;
            usize::try_from(v).map_err(|_| to_py(CoreError::out_of_range(field, v, allowed)))
        };
        let elements = |field: &str, obj: &Bound<'_, PyAny>| -> PyResult<Vec<u32>> {
            let allowed = format!("an integer in [1, {}]", antenna::MAX_ELEMENTS);
            int_list(field, obj, MAX_ANTENNAS, &allowed)?
                .into_iter()
                .map(|x| u32::try_from(x).map_err(|_| to_py(CoreError::out_of_range(field, x, &allowed))))
                .collect()
        };
        let len = pt_w.len()?;
        if len > MAX_ANTENNAS {
            return Err(to_py(CoreError::shape(
                "pt_w",
                format!("({len},)"),
                &format!("at most {MAX_ANTENNAS} entries"),
            )));
        }
        let pt_w: Vec<f64> = pt_w.extract()?;
        let inner = Scenario {
            n_uav: elements("n_uav", n_uav)?,
            n_sbs: elements("n_sbs", n_sbs)?,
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
            m_u: count("m_u", m_u, &format!("an integer in [1, {MAX_ANTENNAS}]"))?,
            m_s_min: count("m_s_min", m_s_min, "an integer in [1, m_u]")?,
            m_d_max: count("m_d_max", m_d_max, "an integer in [0, m_u]")?,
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

fn antennas_arg(antennas: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<usize>>> {
    let Some(obj) = antennas.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    int_list("antennas", obj, MAX_ANTENNAS, "[0, m_u)")?
        .into_iter()
        .map(|a| usize::try_from(a).map_err(|_| to_py(CoreError::out_of_range("antennas", a, "[0, m_u)"))))
        .collect::<PyResult<_>>()
        .map(Some)
}

fn samples_arg(samples: Int) -> PyResult<u64> {
    let allowed = format!("[1, {}]", mc::MAX_SAMPLES);
    let v = samples.value("samples", &allowed)?;
    u64::try_from(v)
        .ok()
        .filter(|&s| (1..=mc::MAX_SAMPLES).contains(&s))
        .ok_or_else(|| to_py(CoreError::out_of_range("samples", v, &allowed)))
}

fn seed_arg(seed: Int) -> PyResult<u64> {
    let allowed = format!("[0, {MAX_SEED}]");
    let v = seed.value("seed", &allowed)?;
    u64::try_from(v).map_err(|_| to_py(CoreError::out_of_range("seed", v, &allowed)))
}

/// G0(N) by the exact lattice sum (cached).
#[pyfunction]
fn g0(n: Int) -> PyResult<f64> {
    Ok(antenna::g0(elements_arg(n)?))
}

fn elements_arg(n: Int) -> PyResult<u32> {
    let allowed = format!("an integer in [1, {}]", antenna::MAX_ELEMENTS);
    let v = n.value("n", &allowed)?;
    u32::try_from(v)
        .ok()
        .filter(|&v| (1..=antenna::MAX_ELEMENTS).contains(&v))
        .ok_or_else(|| to_py(CoreError::out_of_range("n", v, &allowed)))
}

/// G0(N) by adaptive quadrature over the sphere: `(value, relative change of the last refinement)`.
#[pyfunction]
#[pyo3(signature = (n, rtol = 1e-12))]
fn g0_quadrature(py: Python<'_>, n: Int, rtol: f64) -> PyResult<(f64, f64)> {
    let n = elements_arg(n)?;
    if !(rtol.is_finite() && rtol > 0.0) {
        return Err(to_py(CoreError::out_of_range("rtol", rtol, "(0, inf)")));
    }
    run(py, |_| Ok(antenna::g0_quadrature(n, rtol)))
}

/// Normalised power pattern `G_a(N; psi_x, psi_y)` elementwise (equal shapes).
#[pyfunction]
fn array_gain<'py>(
    py: Python<'py>,
    n: Int,
    psi_x: PyReadonlyArrayDyn<'py, f64>,
    psi_y: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let n = elements_arg(n)?;
    if psi_x.shape() != psi_y.shape() {
        return Err(to_py(CoreError::shape("psi_y", shape_str(psi_y.shape()), &shape_str(psi_x.shape()))));
    }
    let shape = psi_x.shape().to_vec();
    // the output, and a copy of each input only where it is not contiguous
    memory::check("psi_x", shape_str(&shape), 24.0 * psi_x.len() as f64).map_err(to_py)?;
    let x = flat("psi_x", &psi_x)?;
    let y = flat("psi_y", &psi_y)?;
    crate::error::ensure_finite("psi_x", &x).map_err(to_py)?;
    crate::error::ensure_finite("psi_y", &y).map_err(to_py)?;
    let (x, y) = (&*x, &*y);
    let out = run(py, |cancel| {
        let mut out = memory::try_filled("psi_x", x.len(), 0.0)?;
        out.par_chunks_mut(ELEMENT_CHUNK).enumerate().for_each(|(c, o)| {
            if cancel.is_cancelled() {
                return;
            }
            let start = c * ELEMENT_CHUNK;
            for (k, v) in o.iter_mut().enumerate() {
                *v = antenna::power_pattern(n, x[start + k], y[start + k]);
            }
        });
        cancel.check()?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape(shape)
}

fn topology(
    uav: &PyReadonlyArrayDyn<'_, f64>,
    sbs: &PyReadonlyArrayDyn<'_, f64>,
    max_sbs: Option<usize>,
) -> PyResult<Topology> {
    Topology::new(point3("uav", uav)?, ground_points("sbs", sbs, max_sbs)?).map_err(to_py)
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
    let rows = sbs.shape().first().copied().unwrap_or(0) as f64;
    // three M_s x M_s matrices
    memory::check("sbs", shape_str(sbs.shape()), 24.0 * rows * rows).map_err(to_py)?;
    let topo = topology(&uav, &sbs, None)?;
    let m = topo.len();
    let (tx, ty) = topo.try_paper_angles().map_err(to_py)?;
    let sep = topo.try_separation_angles().map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("theta_x", square(py, tx, m)?)?;
    d.set_item("theta_y", square(py, ty, m)?)?;
    d.set_item("separation", square(py, sep, m)?)?;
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
    antennas: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let topo = topology(&uav, &sbs, Some(scenario.inner.m_u))?;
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
    antennas: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let topo = topology(&uav, &sbs, Some(scenario.inner.m_u))?;
    let geometry = Geometry::parse(geometry).map_err(to_py)?;
    let antennas = antennas_arg(antennas)?;
    let links = LinkSet::new(&scenario.inner, &topo, antennas.as_deref(), geometry).map_err(to_py)?;
    let m = links.m;
    let n = theta_x.len();
    // the output, and copies of the angles where they are not contiguous
    memory::check("theta_x", shape_str(theta_x.shape()), 8.0 * n as f64 * (m as f64 + 2.0)).map_err(to_py)?;
    let tx = vector("theta_x", &theta_x)?;
    let ty = vector("theta_y", &theta_y)?;
    if tx.len() != ty.len() {
        return Err(to_py(CoreError::shape(
            "theta_y",
            format!("({},)", ty.len()),
            &format!("({},) like theta_x", tx.len()),
        )));
    }
    crate::error::ensure_finite("theta_x", &tx).map_err(to_py)?;
    crate::error::ensure_finite("theta_y", &ty).map_err(to_py)?;
    let (tx, ty, links) = (&*tx, &*ty, &links);
    // Each sample's SINR depends on that sample alone: chunks in parallel give the same values.
    let out = run(py, |cancel| {
        let mut out = memory::try_filled("theta_x", n * m, 0.0)?;
        out.par_chunks_mut(ELEMENT_CHUNK * m.max(1)).enumerate().try_for_each(|(c, o)| {
            cancel.check()?;
            let range = c * ELEMENT_CHUNK..(c * ELEMENT_CHUNK + o.len() / m.max(1));
            o.copy_from_slice(&links.sinr(&tx[range.clone()], &ty[range], los)?);
            Ok(())
        })?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape(vec![n, m])
}

/// One independent topology from Python: `(uav, sbs, antennas)`.
type PyJob<'py> = (PyReadonlyArrayDyn<'py, f64>, PyReadonlyArrayDyn<'py, f64>, Option<Bound<'py, PyAny>>);

fn jobs_arg(sc: &Scenario, jobs: &[PyJob<'_>]) -> PyResult<Vec<Job>> {
    // each job copies its SBSs (at most m_u) and holds a link set while it runs
    memory::check("jobs", jobs.len(), jobs.len() as f64 * memory::job_bytes(sc.m_u)).map_err(to_py)?;
    let mut out = memory::try_with_capacity("jobs", jobs.len()).map_err(to_py)?;
    for (k, (u, s, a)) in jobs.iter().enumerate() {
        let t = topology(u, s, Some(sc.m_u)).map_err(|e| PyValueError::new_err(format!("jobs[{k}]: {e}")))?;
        out.push(Job { topology: t, antennas: antennas_arg(a.as_ref())? });
    }
    Ok(out)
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
    antennas: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let sc = &scenario.inner;
    let job = Job { topology: topology(&uav, &sbs, Some(sc.m_u))?, antennas: antennas_arg(antennas)? };
    let opts = mc_options(samples, seed, geometry)?;
    let est = run_here(py, |c, r| mc::outage_in(sc, &job, &opts, c, r))?;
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
    antennas: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let sc = &scenario.inner;
    let ground = ground_points("sbs", &sbs, Some(sc.m_u))?;
    if ground.is_empty() {
        // with no positions no topology would check it
        return Err(to_py(CoreError::shape("sbs", "(0, 2)", "(M_s, 2) with M_s >= 1")));
    }
    let k = uavs.shape().first().copied().unwrap_or(0);
    // per position: a job with its own copy of the SBSs and link set, and four (M_s,) results
    let per_position = memory::job_bytes(ground.len()) + 64.0 * ground.len() as f64;
    memory::check("uavs", shape_str(uavs.shape()), k as f64 * per_position).map_err(to_py)?;
    let positions = points3("uavs", &uavs)?;
    let antennas = antennas_arg(antennas)?;
    let mut jobs = memory::try_with_capacity("uavs", positions.len()).map_err(to_py)?;
    for (k, &p) in positions.iter().enumerate() {
        let t = Topology::new(p, ground.clone()).map_err(|e| to_py(CoreError::Invalid(format!("uavs[{k}]: {e}"))))?;
        jobs.push(Job { topology: t, antennas: antennas.clone() });
    }
    let opts = mc_options(samples, seed, geometry)?;
    let ests = run(py, |c| mc::outage_batch_with_cancel(sc, &jobs, &opts, c))?;
    let (k, m) = (ests.len(), ground.len());
    let stack = |f: &dyn Fn(&OutageEstimate) -> &Vec<f64>| -> PyResult<Vec<f64>> {
        let mut v = memory::try_with_capacity("uavs", k * m).map_err(to_py)?;
        v.extend(ests.iter().flat_map(|e| f(e).iter().copied()));
        Ok(v)
    };
    let d = PyDict::new(py);
    d.set_item("per_link", PyArray1::from_vec(py, stack(&|e| &e.per_link)?).reshape(vec![k, m])?)?;
    d.set_item("stderr", PyArray1::from_vec(py, stack(&|e| &e.stderr)?).reshape(vec![k, m])?)?;
    d.set_item("outage_given_los", PyArray1::from_vec(py, stack(&|e| &e.outage_given_los)?).reshape(vec![k, m])?)?;
    d.set_item("p_los", PyArray1::from_vec(py, stack(&|e| &e.p_los)?).reshape(vec![k, m])?)?;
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
    let sc = &scenario.inner;
    let jobs = jobs_arg(sc, &jobs)?;
    let opts = mc_options(samples, seed, geometry)?;
    let ests = run(py, |c| mc::outage_batch_with_cancel(sc, &jobs, &opts, c))?;
    ests.into_iter().map(|e| estimate_dict(py, e)).collect()
}

/// `None` for a tolerance or the level cap means the core's default (exported as `QUAD_DEFAULT_*`).
fn quadrature_options(
    geometry: &str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<Int>,
) -> PyResult<QuadratureOptions> {
    let (rtol, atol) = (rtol.unwrap_or(quad::DEFAULT_RTOL), atol.unwrap_or(quad::DEFAULT_ATOL));
    let allowed = format!("an integer in [2, {}]", quad::MAX_LEVELS);
    let max_levels = match max_levels {
        None => quad::DEFAULT_MAX_LEVELS,
        Some(n) => {
            let v = n.value("max_levels", &allowed)?;
            u32::try_from(v).map_err(|_| to_py(CoreError::out_of_range("max_levels", v, &allowed)))?
        }
    };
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
    antennas: Option<&Bound<'py, PyAny>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<Int>,
) -> PyResult<Bound<'py, PyDict>> {
    let sc = &scenario.inner;
    let job = Job { topology: topology(&uav, &sbs, Some(sc.m_u))?, antennas: antennas_arg(antennas)? };
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let mut est = quadrature_jobs(py, sc, std::slice::from_ref(&job), &opts)?;
    quadrature_dict(py, est.remove(0))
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
    max_levels: Option<Int>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let sc = &scenario.inner;
    let jobs = jobs_arg(sc, &jobs)?;
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let ests = quadrature_jobs(py, sc, &jobs, &opts)?;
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
    antennas: Option<&Bound<'py, PyAny>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<Int>,
) -> PyResult<Bound<'py, PyDict>> {
    let sc = &scenario.inner;
    let ground = ground_points("sbs", &sbs, Some(sc.m_u))?;
    if ground.is_empty() {
        // with no positions no topology would check it
        return Err(to_py(CoreError::shape("sbs", "(0, 2)", "(M_s, 2) with M_s >= 1")));
    }
    let k = uavs.shape().first().copied().unwrap_or(0);
    // per position: a job with its own copy of the SBSs and link set, and five (M_s,) results
    let per_position = memory::job_bytes(ground.len()) + 80.0 * ground.len() as f64;
    memory::check("uavs", shape_str(uavs.shape()), k as f64 * per_position).map_err(to_py)?;
    let positions = points3("uavs", &uavs)?;
    let antennas = antennas_arg(antennas)?;
    let opts = quadrature_options(geometry, rtol, atol, max_levels)?;
    let ests = run(py, |c| {
        quad::outage_quadrature_positions_with_cancel(sc, &positions, &ground, antennas.as_deref(), &opts, c)
    })?;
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

/// The allocation keywords `allocate` and `allocate_jobs` share (checked by [`AllocationArgs::options`]).
struct AllocationArgs<'a> {
    power: bool,
    size: bool,
    sizes: Option<Vec<i64>>,
    total_power_w: Option<f64>,
    geometry: &'a str,
    rtol: Option<f64>,
    atol: Option<f64>,
    max_levels: Option<i64>,
    tol: Option<f64>,
    max_evaluations: Option<i64>,
    least_power: bool,
    size_window: Option<i64>,
}

impl AllocationArgs<'_> {
    /// The options, validated (see `AllocationOptions`), with the warm start `start` (if any).
    fn options(&self, start: Option<PyStart>) -> PyResult<AllocationOptions> {
        // the allocation's own default tolerance (the quadrature's default is tighter)
        let quadrature = quadrature_options(
            self.geometry,
            Some(self.rtol.unwrap_or(alloc::DEFAULT_RTOL)),
            self.atol,
            self.max_levels.map(|v| Int(Ok(v))),
        )?;
        let max_evaluations = self.max_evaluations.unwrap_or(i64::from(alloc::DEFAULT_MAX_EVALUATIONS));
        let mut opts = AllocationOptions::new(quadrature.geometry);
        opts.quadrature = quadrature;
        opts.power = self.power;
        opts.size = self.size;
        if let Some(s) = &self.sizes {
            opts.sizes = sizes_arg("sizes", s)?;
        }
        opts.total_power_w = self.total_power_w;
        opts.tol = self.tol.unwrap_or(alloc::DEFAULT_TOL);
        opts.max_evaluations = u32::try_from(max_evaluations).map_err(|_| {
            to_py(CoreError::out_of_range(
                "max_evaluations",
                max_evaluations,
                &format!("an integer in [1, {}]", alloc::MAX_EVALUATIONS),
            ))
        })?;
        opts.least_power = self.least_power;
        opts.size_window = self
            .size_window
            .map(|w| {
                usize::try_from(w).map_err(|_| to_py(CoreError::out_of_range("size_window", w, "None or [0, 512]")))
            })
            .transpose()?;
        if let Some((pt_w, n_uav, jacobian)) = start.filter(|(p, n, j)| p.is_some() || n.is_some() || j.is_some()) {
            opts.start =
                Some(WarmStart { pt_w, n_uav: n_uav.map(|n| sizes_arg("start.n_uav", &n)).transpose()?, jacobian });
        }
        opts.validate().map_err(to_py)?;
        Ok(opts)
    }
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
    antennas: Option<&Bound<'py, PyAny>>,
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
    let job = Job { topology: topology(&uav, &sbs, Some(scenario.inner.m_u))?, antennas: antennas_arg(antennas)? };
    let args = AllocationArgs {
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
        size_window,
    };
    let opts = args.options(Some((start_pt_w, start_n_uav, start_jacobian)))?;
    let sc = &scenario.inner;
    // on the core's fork-safe pool (`run`), cancelled by Ctrl-C between quadrature chunks
    let a = run(py, |c| alloc::allocate_with_cancel(sc, &job, &opts, c))?;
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
    let jobs = jobs_arg(&scenario.inner, &jobs)?;
    let args = AllocationArgs {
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
        size_window,
    };
    // `size_window` applies to the jobs with a warm start only
    let options = |start: Option<PyStart>| {
        let cold = start.as_ref().is_none_or(|(p, n, j)| p.is_none() && n.is_none() && j.is_none());
        if cold {
            AllocationArgs { size_window: None, sizes: args.sizes.clone(), ..args }.options(None)
        } else {
            args.options(start)
        }
    };
    let sc = &scenario.inner;
    let out = match starts {
        None => {
            let opts = options(None)?;
            run(py, |c| alloc::allocate_batch_with_cancel(sc, &jobs, &opts, c))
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
            run(py, |c| alloc::allocate_each_with_cancel(sc, &each, c))
        }
    }?;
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
    let (tx, ty) = run(py, |c| mc::fluctuation_samples_with_cancel(sigma_rad, seed, samples, c))?;
    Ok((PyArray1::from_vec(py, tx), PyArray1::from_vec(py, ty)))
}

/// The memory limit of one call, bytes (see `crate::memory`).
#[pyfunction]
fn memory_limit() -> u64 {
    memory::limit_bytes()
}

/// Raises ValueError, naming `field = value` and the limit, when `nbytes` is above the
/// memory limit (the check the core makes before it allocates, for Python-side work).
#[pyfunction]
fn check_memory(field: &str, value: &str, nbytes: f64) -> PyResult<()> {
    memory::check(field, value, nbytes).map_err(to_py)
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

/// One dense layer `(weight (out, in), bias (out,))` from Python; `field` names it in errors.
fn dense_arg(field: &str, layer: &(PyReadonlyArrayDyn<'_, f64>, PyReadonlyArrayDyn<'_, f64>)) -> PyResult<Dense> {
    let (w, b) = layer;
    let shape = w.shape();
    if shape.len() != 2 {
        return Err(to_py(CoreError::shape(&format!("{field}.weight"), shape_str(shape), "(out, in)")));
    }
    let bias = vector(&format!("{field}.bias"), b)?.into_owned();
    let weight = flat(&format!("{field}.weight"), w)?.into_owned();
    Dense::new(field, weight, (shape[0], shape[1]), bias).map_err(to_py)
}

/// The learned hover value's forward pass (`thzcore.hover_value.HoverValueNetwork`),
/// built once from a pilot file's weights.
#[pyclass(name = "HoverValue", module = "thzcore._core", frozen)]
struct PyHoverValue {
    /// Shared with the decisions it starts ([`PyHoverDecision`]).
    inner: Arc<HoverValue>,
}

#[pymethods]
impl PyHoverValue {
    #[new]
    #[pyo3(signature = (*, log_c0, k_abs, los_a, los_b, n_uav, pair, link))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        log_c0: f64,
        k_abs: f64,
        los_a: f64,
        los_b: f64,
        n_uav: Int,
        pair: Vec<(PyReadonlyArrayDyn<'_, f64>, PyReadonlyArrayDyn<'_, f64>)>,
        link: Vec<(PyReadonlyArrayDyn<'_, f64>, PyReadonlyArrayDyn<'_, f64>)>,
    ) -> PyResult<Self> {
        let snr = SnrModel { log_c0, k_abs, los_a, los_b, n_uav: elements_arg(n_uav)? };
        let pair =
            pair.iter().enumerate().map(|(k, l)| dense_arg(&format!("pair[{k}]"), l)).collect::<PyResult<_>>()?;
        let link =
            link.iter().enumerate().map(|(k, l)| dense_arg(&format!("link[{k}]"), l)).collect::<PyResult<_>>()?;
        Ok(PyHoverValue { inner: Arc::new(HoverValue::new(snr, pair, link).map_err(to_py)?) })
    }

    /// Predicted `log P_out,i` (K, M) at `points` (K, 3) for the SBSs `sbs` (M, 2).
    fn per_link<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
        sbs: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = points3("points", &points)?;
        let s = ground_points("sbs", &sbs, None)?;
        let out = py.detach(|| self.inner.per_link(&p, &s)).map_err(to_py)?;
        PyArray1::from_vec(py, out).reshape(vec![p.len(), s.len()])
    }

    /// Predicted `log max_i P_out,i` (K,) at `points` (K, 3) for the SBSs `sbs` (M, 2).
    fn network<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
        sbs: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = points3("points", &points)?;
        let s = ground_points("sbs", &sbs, None)?;
        let out = py.detach(|| self.inner.network(&p, &s)).map_err(to_py)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// The decision (`thzcore.hover_value.best_candidate`): the candidate (3,) m with the
    /// lowest value among `extra` (n, 3) and the topology's candidates, after the polish.
    #[pyo3(signature = (sbs, extra, *, area_m, h_min, h_max, grid_xy, altitudes, starts, steps_m))]
    #[allow(clippy::too_many_arguments)]
    fn best_candidate<'py>(
        &self,
        py: Python<'py>,
        sbs: PyReadonlyArrayDyn<'py, f64>,
        extra: PyReadonlyArrayDyn<'py, f64>,
        area_m: f64,
        h_min: f64,
        h_max: f64,
        grid_xy: Int,
        altitudes: Vec<f64>,
        starts: Int,
        steps_m: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut decision = self.decision(sbs, extra, area_m, h_min, h_max, grid_xy, altitudes, starts, steps_m)?;
        decision.finish(py)
    }

    /// The same decision one stage at a time (`thzcore.hover_value.decision`): nothing is
    /// scored until its first `step`.
    #[pyo3(signature = (sbs, extra, *, area_m, h_min, h_max, grid_xy, altitudes, starts, steps_m))]
    #[allow(clippy::too_many_arguments)]
    fn decision<'py>(
        &self,
        sbs: PyReadonlyArrayDyn<'py, f64>,
        extra: PyReadonlyArrayDyn<'py, f64>,
        area_m: f64,
        h_min: f64,
        h_max: f64,
        grid_xy: Int,
        altitudes: Vec<f64>,
        starts: Int,
        steps_m: Vec<f64>,
    ) -> PyResult<PyHoverDecision> {
        let s = ground_points("sbs", &sbs, None)?;
        let extra = points3("extra", &extra)?;
        let search = Search {
            area_m,
            h_min,
            h_max,
            grid_xy: count_arg("grid_xy", grid_xy, 0, 1000)?,
            altitudes,
            starts: count_arg("starts", starts, 1, 1_000_000)?,
            steps_m,
        };
        let inner = hover_decision::Decision::new(Arc::clone(&self.inner), &s, &extra, search).map_err(to_py)?;
        Ok(PyHoverDecision { inner })
    }
}

/// A decision under the hover value run a stage at a time (`HoverValue.decision`).
#[pyclass(name = "HoverDecision", module = "thzcore._core")]
struct PyHoverDecision {
    inner: hover_decision::Decision<Arc<HoverValue>>,
}

impl PyHoverDecision {
    /// Scores at most `points` more points on the core's pool (its scoring shares a call
    /// between two threads) with the GIL released (short: no signal polling); the best
    /// point so far.
    fn run<'py>(&mut self, py: Python<'py>, points: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pool = crate::pool::current().map_err(to_py)?;
        let inner = &mut self.inner;
        let best = py.detach(|| pool.install(|| inner.step(points))).map_err(to_py)?;
        let best = best.expect("at least one point is scored by the first call");
        Ok(PyArray1::from_vec(py, best.to_vec()))
    }
}

#[pymethods]
impl PyHoverDecision {
    /// Scores at most `points` more points (>= 1; nothing once done), on through the
    /// stages; the best point (3,) m found so far.
    fn step<'py>(&mut self, py: Python<'py>, points: Int) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let points = count_arg("points", points, 1, i64::MAX)?;
        self.run(py, points)
    }

    /// Scores the points left; the decision's answer (3,) m.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.run(py, usize::MAX)
    }

    /// Stages in all: the candidates, then one per polish half-width.
    #[getter]
    fn stages(&self) -> usize {
        self.inner.stages()
    }

    #[getter]
    fn stages_done(&self) -> usize {
        self.inner.stages_done()
    }

    #[getter]
    fn points_scored(&self) -> usize {
        self.inner.points_scored()
    }

    #[getter]
    fn done(&self) -> bool {
        self.inner.is_done()
    }
}

/// An integer count in `[lo, hi]`, else ValueError naming `field`.
fn count_arg(field: &str, v: Int, lo: i64, hi: i64) -> PyResult<usize> {
    let allowed = format!("an integer in [{lo}, {hi}]");
    let v = v.value(field, &allowed)?;
    if !(lo..=hi).contains(&v) {
        return Err(to_py(CoreError::out_of_range(field, v, &allowed)));
    }
    Ok(v as usize)
}

/// The decision's candidates without the caller's (`thzcore.hover_value.fixed_candidates`),
/// (n, 3) m.
#[pyfunction]
#[pyo3(signature = (sbs, *, area_m, h_min, h_max, grid_xy, altitudes))]
fn hover_candidates<'py>(
    py: Python<'py>,
    sbs: PyReadonlyArrayDyn<'py, f64>,
    area_m: f64,
    h_min: f64,
    h_max: f64,
    grid_xy: Int,
    altitudes: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let s = ground_points("sbs", &sbs, None)?;
    let search = Search {
        area_m,
        h_min,
        h_max,
        grid_xy: count_arg("grid_xy", grid_xy, 0, 1000)?,
        altitudes,
        starts: 1,
        steps_m: vec![],
    };
    let c = search.candidates_checked(&s).map_err(to_py)?;
    let n = c.len();
    PyArray1::from_vec(py, c.into_flattened()).reshape(vec![n, 3])
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_class::<PyHoverValue>()?;
    m.add_class::<PyHoverDecision>()?;
    m.add_function(wrap_pyfunction!(hover_candidates, m)?)?;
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
    m.add_function(wrap_pyfunction!(memory_limit, m)?)?;
    m.add_function(wrap_pyfunction!(env::motion_steps, m)?)?;
    m.add_function(wrap_pyfunction!(env::env_evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(env::dot3_rows, m)?)?;
    m.add_function(wrap_pyfunction!(check_memory, m)?)?;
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
    m.add("MAX_ANTENNAS", MAX_ANTENNAS)?;
    m.add("MAX_SEED", MAX_SEED)?;
    m.add("GEOMETRIES", PyTuple::new(m.py(), [Geometry::Exact3d.name(), Geometry::Paper.name()])?)?;
    m.add("SCENARIO_DEFAULTS", scenario_defaults(m.py())?)?;
    m.add("MEMORY_LIMIT_VARIABLE", memory::LIMIT_VARIABLE)?;
    Ok(())
}
