//! One control step of the full variant's point-mass model (docs/model.md#motion) for many
//! UAVs at once: the acceleration and velocity actions of `thzcore.actuation` and the step
//! of `thzcore.kinematics.accel_step_xyz`.
//!
//! The Python module is the reference and this is a transcription of it: the same IEEE
//! operations in the same order (Python evaluates `a * b * c` as `(a * b) * c`; Rust never
//! fuses a multiply-add on its own), Python's `min`/`max` (the first argument unless the
//! second is strictly smaller/larger, which fixes signed zeros) and its integer steps on
//! exact integers held as floats. So both give the same bits, and a flight does not depend
//! on which of them moved the UAV.
//!
//! One operation is the machine's: the Python norm is the square root of numpy's dot
//! product of the 3-vector, which the BLAS kernel may round as three products summed or as
//! a chain of fused multiply-adds. [`DotRounding`] names the two; the caller says which one
//! numpy does here (`thzcore.motion` probes it once and keeps the Python path when it is
//! neither).

/// Braking reserve per axis as a share of `a_max` (three axes braking at once stay within `a_max`).
fn braking_share() -> f64 {
    1.0 / 3f64.sqrt()
}
/// A position this close outside a face (rounding of a safe step) is put on the face.
const ROUNDING_M: f64 = 1e-9;
const BISECTION_STEPS: usize = 60;
/// Relative margin beyond which the plain sum of squares decides `|v| <= r` like the norm.
const DECISIVE: f64 = 1e-12;

/// How numpy's dot product of a 3-vector with itself rounds on this machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DotRounding {
    /// `(x x + y y) + z z`, each product rounded.
    Plain,
    /// `fma(z, z, fma(y, y, x x))`.
    Fused,
}

/// The flight box and the limits of the point-mass model.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub area_m: f64,
    pub h_min: f64,
    pub h_max: f64,
    pub v_max: f64,
    pub a_max: f64,
    pub dt: f64,
}

/// How the action commands the UAV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// `a_max a / max(1, |a|)` m/s^2.
    Acceleration,
    /// The velocity `v_max a / max(1, |a|)`, reached with at most `a_max`.
    Velocity,
}

/// One UAV's step: end state, the applied acceleration and which axes were braked/stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub acceleration: [f64; 3],
    pub max_accel: f64,
    pub stopped: [bool; 3],
    pub braked: [bool; 3],
}

/// Python's `max(a, b)`: `a` unless `b > a`.
fn py_max(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

/// Python's `min(a, b)`: `a` unless `b < a`.
fn py_min(a: f64, b: f64) -> f64 {
    if b < a {
        b
    } else {
        a
    }
}

/// numpy's `v.dot(v)` for `v = (x, y, z)` under `rounding`.
pub fn dot3(x: f64, y: f64, z: f64, rounding: DotRounding) -> f64 {
    match rounding {
        DotRounding::Plain => x * x + y * y + z * z,
        DotRounding::Fused => z.mul_add(z, y.mul_add(y, x * x)),
    }
}

fn norm3(v: [f64; 3], rounding: DotRounding) -> f64 {
    dot3(v[0], v[1], v[2], rounding).sqrt()
}

/// `norm3(v) <= radius`, from the plain sum unless it is within the margin.
fn within(v: [f64; 3], radius: f64, rounding: DotRounding) -> bool {
    let s = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let r2 = radius * radius;
    if s < r2 * (1.0 - DECISIVE) {
        return true;
    }
    if s > r2 * (1.0 + DECISIVE) {
        return false;
    }
    norm3(v, rounding) <= radius
}

/// numpy's `clip(x, low, high)` with array bounds: `low` unless `x > low`, then `high` unless below it.
fn clip(x: f64, low: f64, high: f64) -> f64 {
    let m = if x > low { x } else { low };
    if m < high {
        m
    } else {
        high
    }
}

fn clip_norm3(v: [f64; 3], limit: f64, rounding: DotRounding) -> [f64; 3] {
    let norm = norm3(v, rounding);
    if norm > limit {
        let s = limit / norm;
        return [v[0] * s, v[1] * s, v[2] * s];
    }
    v
}

/// Largest acceleration toward a face at distance `d` (speed `u` toward it) after which the
/// step stays in front of the face and can still brake; `None` when the state is not safe.
fn toward_limit(d: f64, u: f64, b: f64, dt: f64) -> Option<f64> {
    let slack = d - u * dt / 2.0;
    if slack < -ROUNDING_M {
        return None;
    }
    let q = py_max(slack, 0.0) * 2.0 / (b * dt * dt);
    let mut n = (((1.0 + 4.0 * q).sqrt() - 1.0) / 2.0).floor();
    while n > 0.0 && n * (n + 1.0) > q {
        n -= 1.0;
    }
    while (n + 1.0) * (n + 2.0) <= q {
        n += 1.0;
    }
    let r = (py_max(slack, 0.0) - b * dt * dt * n * (n + 1.0) / 2.0) / ((n + 1.0) * dt);
    let w = n * b * dt + py_min(py_max(r, 0.0), b * dt);
    Some((w - u) / dt)
}

type Bounds = ([f64; 3], [f64; 3], bool);

/// Per-axis acceleration bounds that keep the next state safe, or `None` when no command
/// of norm `a_max` can bind (far from every face).
fn bounds(lim: &Limits, position: [f64; 3], velocity: [f64; 3]) -> Option<Bounds> {
    let (dt, a_max) = (lim.dt, lim.a_max);
    let b = braking_share() * a_max;
    let faces = [(0.0, lim.area_m), (0.0, lim.area_m), (lim.h_min, lim.h_max)];
    let mut found: Option<([f64; 3], [f64; 3])> = None;
    let mut safe = true;
    for i in 0..3 {
        let (lo, hi) = faces[i];
        let (p, v) = (position[i], velocity[i]);
        let w = v.abs() + a_max * dt;
        let reach = (v.abs() + 0.5 * w) * dt + w * w / (2.0 * b) + b * dt * dt / 8.0;
        if py_min(hi - p, p - lo) > reach {
            continue;
        }
        let (low, high) = found.get_or_insert(([f64::NEG_INFINITY; 3], [f64::INFINITY; 3]));
        let up = toward_limit(hi - p, v, b, dt);
        let down = toward_limit(p - lo, -v, b, dt);
        // the reference's test, `up is None or down is None or -down > up` (a NaN bound keeps the interval)
        let interval = match (up, down) {
            (Some(up), Some(down)) if -down > up => None,
            (Some(up), Some(down)) => Some((-down, up)),
            _ => None,
        };
        if let Some((lo_a, hi_a)) = interval {
            low[i] = lo_a;
            high[i] = hi_a;
        } else {
            safe = false;
            let brake = py_min(py_max(-v / dt, -b), b);
            low[i] = brake;
            high[i] = brake;
        }
    }
    found.map(|(low, high)| (low, high, safe))
}

/// Euclidean projection of `a` onto the ball of `radius` intersected with the box, by
/// bisection on the scale of `a` (as the Python reference does it).
fn project_ball_box(a: [f64; 3], radius: f64, low: [f64; 3], high: [f64; 3], rounding: DotRounding) -> [f64; 3] {
    let clipped =
        |t: f64| [clip(t * a[0], low[0], high[0]), clip(t * a[1], low[1], high[1]), clip(t * a[2], low[2], high[2])];
    let full = [clip(a[0], low[0], high[0]), clip(a[1], low[1], high[1]), clip(a[2], low[2], high[2])];
    if within(full, radius, rounding) {
        return full;
    }
    let (mut t_in, mut t_out) = (0.0, 1.0);
    for _ in 0..BISECTION_STEPS {
        let t = 0.5 * (t_in + t_out);
        if within(clipped(t), radius, rounding) {
            t_in = t;
        } else {
            t_out = t;
        }
    }
    clipped(t_in)
}

/// The boundary rules applied to a tentative move; a position at most `rounding` outside
/// a face is put on the face and is not a stop.
fn apply_bounds(
    lim: &Limits,
    old: [f64; 3],
    new: [f64; 3],
    vel: [f64; 3],
    rounding: f64,
) -> ([f64; 3], [f64; 3], [bool; 3]) {
    let (mut pos, mut v) = (new, vel);
    let mut stopped = [false; 3];
    let w = lim.area_m;
    for axis in 0..2 {
        let c = pos[axis];
        if c < 0.0 || c > w {
            let outside = py_max(-c, c - w);
            pos[axis] = py_min(py_max(c, 0.0), w);
            if outside > rounding {
                v[axis] = 0.0;
                stopped[axis] = true;
            }
        }
    }
    let (z, h_min, h_max) = (pos[2], lim.h_min, lim.h_max);
    if z < h_min || z > h_max {
        let outside = py_max(h_min - z, z - h_max);
        if outside > rounding {
            pos[2] = old[2];
            v[2] = 0.0;
            stopped[2] = true;
        } else {
            pos[2] = py_min(py_max(z, h_min), h_max);
        }
    }
    (pos, v, stopped)
}

/// `kinematics.accel_step_xyz`: one step under the commanded acceleration `accel`
/// (`|accel| <= a_max`).
pub fn accel_step(
    lim: &Limits,
    position: [f64; 3],
    velocity: [f64; 3],
    accel: [f64; 3],
    rounding: DotRounding,
) -> Move {
    let dt = lim.dt;
    let mut braked = [false; 3];
    let mut safe = true;
    let mut a = accel;
    if let Some((low, high, is_safe)) = bounds(lim, position, velocity) {
        safe = is_safe;
        braked = [0, 1, 2].map(|i| accel[i] < low[i] || accel[i] > high[i]);
        if braked.iter().any(|&b| b) {
            a = project_ball_box(accel, lim.a_max, low, high, rounding);
        }
    }
    let [vx, vy, vz] = velocity;
    let n = clip_norm3([vx + a[0] * dt, vy + a[1] * dt, vz + a[2] * dt], lim.v_max, rounding);
    let e = [(n[0] - vx) / dt, (n[1] - vy) / dt, (n[2] - vz) / dt];
    let tentative = [0, 1, 2].map(|i| position[i] + velocity[i] * dt + 0.5 * e[i] * dt * dt);
    let (pos, vel, stopped) = apply_bounds(lim, position, tentative, n, if safe { ROUNDING_M } else { 0.0 });
    Move { position: pos, velocity: vel, acceleration: e, max_accel: norm3(e, rounding), stopped, braked }
}

/// `thzcore.actuation.actuate` for the acceleration and velocity commands: the action
/// `a` in [-1, 1]^3 mapped into the unit ball, the command it gives, then [`accel_step`].
pub fn actuate(
    lim: &Limits,
    command: Command,
    position: [f64; 3],
    velocity: [f64; 3],
    action: [f64; 3],
    rounding: DotRounding,
) -> Move {
    let scale = py_max(1.0, norm3(action, rounding));
    let u = action.map(|c| c / scale);
    let accel = match command {
        Command::Acceleration => u.map(|c| lim.a_max * c),
        Command::Velocity => {
            let (v_max, dt) = (lim.v_max, lim.dt);
            clip_norm3([0, 1, 2].map(|i| (v_max * u[i] - velocity[i]) / dt), lim.a_max, rounding)
        }
    };
    accel_step(lim, position, velocity, accel, rounding)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits { area_m: 150.0, h_min: 50.0, h_max: 100.0, v_max: 10.0, a_max: 5.0, dt: 0.25 }
    }

    #[test]
    fn far_from_the_faces_the_command_is_applied_as_is() {
        // v + a dt stays inside the speed ball: the closed form of constant acceleration
        let lim = limits();
        let m = actuate(
            &lim,
            Command::Acceleration,
            [75.0, 75.0, 75.0],
            [1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            DotRounding::Plain,
        );
        let dt = lim.dt;
        assert_eq!(m.acceleration, [5.0, 0.0, 0.0]);
        assert_eq!(m.velocity, [1.0 + 5.0 * dt, 0.0, 0.0]);
        assert!((m.position[0] - (75.0 + dt + 0.5 * 5.0 * dt * dt)).abs() < 1e-12);
        assert_eq!(m.braked, [false; 3]);
        assert_eq!(m.stopped, [false; 3]);
    }

    #[test]
    fn full_thrust_at_a_face_brakes_to_rest_inside_the_box() {
        let lim = limits();
        let (mut p, mut v) = ([140.0, 75.0, 75.0], [0.0; 3]);
        let mut braked = false;
        for _ in 0..400 {
            let m = actuate(&lim, Command::Acceleration, p, v, [1.0, 0.0, 0.0], DotRounding::Plain);
            assert!(m.position[0] <= lim.area_m && m.max_accel <= lim.a_max * (1.0 + 1e-12));
            assert_eq!(m.stopped, [false; 3]);
            braked |= m.braked[0];
            (p, v) = (m.position, m.velocity);
        }
        assert!(braked);
        assert!(v[0].abs() < 1e-9 && (lim.area_m - p[0]) < 1e-6, "at rest at the face: {p:?} {v:?}");
    }

    #[test]
    fn the_velocity_command_reaches_its_velocity() {
        let lim = limits();
        let (mut p, mut v) = ([75.0, 75.0, 75.0], [0.0; 3]);
        for _ in 0..20 {
            let m = actuate(&lim, Command::Velocity, p, v, [0.0, 0.5, 0.0], DotRounding::Fused);
            (p, v) = (m.position, m.velocity);
        }
        assert!((v[1] - 0.5 * lim.v_max).abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn the_two_dot_roundings_differ_only_in_the_last_bits() {
        let (x, y, z) = (0.1, 0.7, 1.3);
        let (p, f) = (dot3(x, y, z, DotRounding::Plain), dot3(x, y, z, DotRounding::Fused));
        assert!((p - f).abs() <= 4.0 * f64::EPSILON * p);
        assert!((p - (0.01 + 0.49 + 1.69)).abs() < 1e-15);
    }
}
