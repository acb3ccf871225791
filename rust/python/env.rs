//! The full-variant env's calls: the motion of N copies, and their outage with the
//! geometric part of their observations in one batched core call. Arrays in, arrays out
//! (no per-copy Python objects); the env's Python keeps the state, the randomness and
//! the log-outage entries of the observation (numpy's logarithm).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use super::{mc_options, quadrature_jobs, quadrature_options, run, shape_str, to_py, Int, PyScenario};
use crate::error::CoreError;
use crate::geometry::Topology;
use crate::memory;
use crate::motion::{self, Command, DotRounding, Limits};
use crate::outage::{self as mc, Job, OutageEstimate};

/// Rows of an `(N, k)` float64 array, checked.
fn rows<'a>(field: &str, a: &'a PyReadonlyArrayDyn<'_, f64>, n: Option<usize>, k: usize) -> PyResult<&'a [f64]> {
    let s = a.shape();
    let ok = s.len() == 2 && s[1] == k && n.is_none_or(|n| s[0] == n);
    if !ok {
        let want = match n {
            Some(n) => format!("({n}, {k})"),
            None => format!("(N, {k})"),
        };
        return Err(to_py(CoreError::shape(field, shape_str(s), &want)));
    }
    let v = a.as_slice().map_err(|_| to_py(CoreError::Invalid(format!("{field} must be C-contiguous"))))?;
    crate::error::ensure_finite(field, v).map_err(to_py)?;
    Ok(v)
}

fn triple(v: &[f64], i: usize) -> [f64; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

fn rounding_arg(rounding: &str) -> PyResult<DotRounding> {
    match rounding {
        "plain" => Ok(DotRounding::Plain),
        "fused" => Ok(DotRounding::Fused),
        other => Err(to_py(CoreError::out_of_range("rounding", format!("{other:?}"), "'plain' or 'fused'"))),
    }
}

fn limits(scenario: &PyScenario) -> Limits {
    let sc = &scenario.inner;
    Limits { area_m: sc.area_m, h_min: sc.h_min, h_max: sc.h_max, v_max: sc.v_max, a_max: sc.a_max, dt: sc.dt }
}

fn table<'py>(py: Python<'py>, v: Vec<f64>, n: usize, k: usize) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(vec![n, k])?.into_any())
}

fn flags<'py>(py: Python<'py>, v: Vec<bool>, n: usize) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(vec![n, 3])?.into_any())
}

/// numpy's `v.dot(v)` of each row of `values` (K, 3) under `rounding` ("plain" or "fused"):
/// what `thzcore.motion` compares with numpy to learn how this machine rounds it.
#[pyfunction]
pub(super) fn dot3_rows<'py>(
    py: Python<'py>,
    values: PyReadonlyArrayDyn<'py, f64>,
    rounding: &str,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let rounding = rounding_arg(rounding)?;
    let v = rows("values", &values, None, 3)?;
    let out: Vec<f64> = v.chunks_exact(3).map(|p| motion::dot3(p[0], p[1], p[2], rounding)).collect();
    Ok(PyArray1::from_vec(py, out))
}

/// One control step of N UAVs under the acceleration or velocity command (`thzcore.actuation`):
/// `positions`, `velocities`, `actions` (N, 3), actions in [-1, 1]. Returns the new positions
/// and velocities, the applied accelerations (N, 3), the largest acceleration (N,), and the
/// stopped and braked axes (N, 3) bool.
#[pyfunction]
pub(super) fn motion_steps<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    command: &str,
    positions: PyReadonlyArrayDyn<'py, f64>,
    velocities: PyReadonlyArrayDyn<'py, f64>,
    actions: PyReadonlyArrayDyn<'py, f64>,
    rounding: &str,
) -> PyResult<Bound<'py, PyTuple>> {
    let command = match command {
        "acceleration" => Command::Acceleration,
        "velocity" => Command::Velocity,
        other => {
            return Err(to_py(CoreError::out_of_range("command", format!("{other:?}"), "'acceleration' or 'velocity'")))
        }
    };
    let rounding = rounding_arg(rounding)?;
    let p = rows("positions", &positions, None, 3)?;
    let n = p.len() / 3;
    let v = rows("velocities", &velocities, Some(n), 3)?;
    let a = rows("actions", &actions, Some(n), 3)?;
    if let Some(bad) = a.iter().find(|c| c.abs() > 1.0) {
        return Err(to_py(CoreError::out_of_range("actions", bad, "components in [-1, 1]")));
    }
    let lim = limits(scenario);
    let (mut pos, mut vel, mut acc) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
    let (mut peak, mut stopped, mut braked) =
        (Vec::with_capacity(n), Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
    for i in 0..n {
        let m = motion::actuate(&lim, command, triple(p, i), triple(v, i), triple(a, i), rounding);
        pos.extend(m.position);
        vel.extend(m.velocity);
        acc.extend(m.acceleration);
        peak.push(m.max_accel);
        stopped.extend(m.stopped);
        braked.extend(m.braked);
    }
    PyTuple::new(
        py,
        [
            table(py, pos, n, 3)?,
            table(py, vel, n, 3)?,
            table(py, acc, n, 3)?,
            PyArray1::from_vec(py, peak).into_any(),
            flags(py, stopped, n)?,
            flags(py, braked, n)?,
        ],
    )
}

/// The observation's numbers before the slots and the geometric ones of each slot, as
/// `thzcore.observation.full_observation` computes them (float64, before its clip); the
/// log-outage entries of active slots are left at 0 for the caller.
fn geometry_features(
    lim: &Limits,
    position: [f64; 3],
    velocity: [f64; 3],
    target: Option<[f64; 3]>,
    slots: &[f64],
    active: &[bool],
    out: &mut Vec<f64>,
) {
    let (w, h_min, h_span, v_max) = (lim.area_m, lim.h_min, lim.h_max - lim.h_min, lim.v_max);
    let normalised = |p: [f64; 3]| [2.0 * p[0] / w - 1.0, 2.0 * p[1] / w - 1.0, 2.0 * (p[2] - h_min) / h_span - 1.0];
    out.extend(normalised(position));
    out.extend(velocity.map(|c| c / v_max));
    if let Some(t) = target {
        out.extend(normalised(t));
    }
    for (j, &on) in active.iter().enumerate() {
        if on {
            out.extend([(slots[2 * j] - position[0]) / w, (slots[2 * j + 1] - position[1]) / w, 1.0, 0.0]);
        } else {
            out.extend([0.0, 0.0, 0.0, -1.0]);
        }
    }
}

/// The outage of N full-variant env copies in one batched core call, with the geometric
/// part of their observations.
///
/// `positions`, `velocities` (N, 3); `targets` (N, 3) or None (the waypoint action's);
/// `slot_positions` (N, m_u, 2) SBS ground positions by antenna slot and `active` (N, m_u)
/// which slots hold one (at least one per copy); `method` "quadrature" (with `rtol`) or
/// "mc" (with `samples`, `seed`). Returns `(observation (N, size), per_link, stderr, p_los,
/// outage_given_los (N, m_u) by slot (0 where no SBS), then lists of N: samples, worst
/// (the network outage: the first largest link in slot order), worst_slot, worst_stderr,
/// qos; and unconverged: `(copy, levels, directions, largest error estimate)` of each copy
/// whose quadrature stopped before its tolerance)`.
#[pyfunction]
#[pyo3(signature = (scenario, positions, velocities, targets, slot_positions, active, method, samples, seed,
    geometry, rtol))]
#[allow(clippy::too_many_arguments)]
pub(super) fn env_evaluate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    positions: PyReadonlyArrayDyn<'py, f64>,
    velocities: PyReadonlyArrayDyn<'py, f64>,
    targets: Option<PyReadonlyArrayDyn<'py, f64>>,
    slot_positions: PyReadonlyArrayDyn<'py, f64>,
    active: PyReadonlyArrayDyn<'py, bool>,
    method: &str,
    samples: Int,
    seed: Int,
    geometry: &str,
    rtol: Option<f64>,
) -> PyResult<Bound<'py, PyTuple>> {
    let sc = &scenario.inner;
    let m_u = sc.m_u;
    let p = rows("positions", &positions, None, 3)?;
    let n = p.len() / 3;
    let v = rows("velocities", &velocities, Some(n), 3)?;
    let t = match &targets {
        Some(t) => Some(rows("targets", t, Some(n), 3)?),
        None => None,
    };
    let s = slot_positions.shape();
    if s != [n, m_u, 2] {
        return Err(to_py(CoreError::shape("slot_positions", shape_str(s), &format!("({n}, {m_u}, 2)"))));
    }
    let slots = slot_positions
        .as_slice()
        .map_err(|_| to_py(CoreError::Invalid("slot_positions must be C-contiguous".into())))?;
    crate::error::ensure_finite("slot_positions", slots).map_err(to_py)?;
    if active.shape() != [n, m_u] {
        return Err(to_py(CoreError::shape("active", shape_str(active.shape()), &format!("({n}, {m_u})"))));
    }
    let on = active.as_slice().map_err(|_| to_py(CoreError::Invalid("active must be C-contiguous".into())))?;
    memory::check("positions", n, n as f64 * memory::job_bytes(m_u)).map_err(to_py)?;
    let mut jobs = Vec::with_capacity(n);
    for i in 0..n {
        let row = &on[i * m_u..(i + 1) * m_u];
        let antennas: Vec<usize> = (0..m_u).filter(|&j| row[j]).collect();
        let ground = antennas.iter().map(|&j| [slots[2 * (i * m_u + j)], slots[2 * (i * m_u + j) + 1]]).collect();
        let topology = Topology::new(triple(p, i), ground)
            .map_err(|e| to_py(CoreError::Invalid(format!("positions[{i}]: {e}"))))?;
        jobs.push(Job { topology, antennas: Some(antennas) });
    }
    type Convergence = (Vec<f64>, Vec<bool>, Vec<u32>, Vec<u64>);
    let (estimates, (errors, converged, levels, directions)): (Vec<OutageEstimate>, Convergence) = match method {
        "quadrature" => {
            let opts = quadrature_options(geometry, rtol, None, None)?;
            let q = quadrature_jobs(py, sc, &jobs, &opts)?;
            let errors = q
                .iter()
                .map(|e| e.error_given_los.iter().chain(&e.error_given_nlos).copied().fold(f64::NEG_INFINITY, f64::max))
                .collect();
            let converged = q.iter().map(|e| e.converged).collect();
            let levels = q.iter().map(|e| e.levels).collect();
            let directions = q.iter().map(|e| e.directions as u64).collect();
            (q.into_iter().map(|e| e.estimate).collect(), (errors, converged, levels, directions))
        }
        "mc" => {
            let opts = mc_options(samples, seed, geometry)?;
            let e = run(py, |c| mc::outage_batch_with_cancel(sc, &jobs, &opts, c))?;
            (e, (vec![0.0; n], vec![true; n], vec![0; n], vec![0; n]))
        }
        other => {
            return Err(to_py(CoreError::out_of_range("method", format!("{other:?}"), "'quadrature' or 'mc'")));
        }
    };
    let lim = limits(scenario);
    let size = 6 + if t.is_some() { 3 } else { 0 } + 4 * m_u;
    let mut obs = Vec::with_capacity(n * size);
    let by_slot = || vec![0.0; n * m_u];
    let (mut per_link, mut stderr, mut p_los, mut given_los) = (by_slot(), by_slot(), by_slot(), by_slot());
    let (mut worst, mut worst_slot, mut worst_stderr, mut qos) =
        (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for (i, (job, e)) in jobs.iter().zip(&estimates).enumerate() {
        let row = &on[i * m_u..(i + 1) * m_u];
        geometry_features(
            &lim,
            triple(p, i),
            triple(v, i),
            t.map(|t| triple(t, i)),
            &slots[2 * i * m_u..2 * (i + 1) * m_u],
            row,
            &mut obs,
        );
        let antennas = job.antennas.as_deref().unwrap_or(&[]);
        for (k, &j) in antennas.iter().enumerate() {
            per_link[i * m_u + j] = e.per_link[k];
            stderr[i * m_u + j] = e.stderr[k];
            p_los[i * m_u + j] = e.p_los[k];
            given_los[i * m_u + j] = e.outage_given_los[k];
        }
        // Python's max over the links in slot order and list.index: the first largest
        let mut best = 0;
        for k in 1..e.per_link.len() {
            if e.per_link[k] > e.per_link[best] {
                best = k;
            }
        }
        worst.push(e.per_link[best]);
        worst_slot.push(antennas[best] as i64);
        worst_stderr.push(e.stderr[best]);
        qos.push(e.per_link.iter().all(|&q| q < sc.p_out_th));
    }
    let samples: Vec<u64> = estimates.iter().map(|e| e.samples).collect();
    // (copy, levels, directions, worst error estimate) of the copies whose quadrature missed its tolerance
    let unconverged: Vec<(usize, u32, u64, f64)> =
        (0..n).filter(|&k| !converged[k]).map(|k| (k, levels[k], directions[k], errors[k])).collect();
    let items: Vec<Bound<'py, PyAny>> = vec![
        table(py, obs, n, size)?,
        table(py, per_link, n, m_u)?,
        table(py, stderr, n, m_u)?,
        table(py, p_los, n, m_u)?,
        table(py, given_los, n, m_u)?,
        samples.into_pyobject(py)?.into_any(),
        worst.into_pyobject(py)?.into_any(),
        worst_slot.into_pyobject(py)?.into_any(),
        worst_stderr.into_pyobject(py)?.into_any(),
        qos.into_pyobject(py)?.into_any(),
        unconverged.into_pyobject(py)?.into_any(),
    ];
    PyTuple::new(py, items)
}
