//! Positions to pattern arguments (docs/model.md#geometry): link directions, panel frames,
//! the fluctuation rotation, the paper's spatial angles and elevations.

use nalgebra::{Matrix3, Vector3};

use crate::error::{ensure_finite, CoreError, Result};

/// Orthonormal frame of one UAV panel: `z` is boresight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanelFrame {
    pub x: Vector3<f64>,
    pub y: Vector3<f64>,
    pub z: Vector3<f64>,
}

/// Nominal frame of a panel pointed along unit vector `u`:
/// `x' = normalize(e_z x u)` (or `e_x` when the SBS is straight below), `y' = z' x x'`.
pub fn panel_frame(u: &Vector3<f64>) -> PanelFrame {
    let cross = Vector3::z().cross(u);
    let norm = cross.norm();
    let x = if norm < 1e-9 { Vector3::x() } else { cross / norm };
    let y = u.cross(&x);
    PanelFrame { x, y, z: *u }
}

/// The UAV body rotation `R = R_y(theta_y) R_x(theta_x)` (about world x, then y).
pub fn body_rotation(theta_x: f64, theta_y: f64) -> Matrix3<f64> {
    let (sa, ca) = theta_x.sin_cos();
    let (sb, cb) = theta_y.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, ca, -sa, 0.0, sa, ca);
    let ry = Matrix3::new(cb, 0.0, sb, 0.0, 1.0, 0.0, -sb, 0.0, cb);
    ry * rx
}

/// A UAV position and the ground SBSs it serves, checked once.
#[derive(Debug, Clone)]
pub struct Topology {
    pub uav: Vector3<f64>,
    /// Ground positions `(x, y)`; z = 0.
    pub sbs: Vec<[f64; 2]>,
}

impl Topology {
    pub fn new(uav: [f64; 3], sbs: Vec<[f64; 2]>) -> Result<Self> {
        ensure_finite("uav", &uav)?;
        if uav[2] <= 0.0 {
            return Err(CoreError::out_of_range(
                "uav[2] (altitude)",
                uav[2],
                "> 0 m: the UAV must be above the ground plane where the SBSs are",
            ));
        }
        if sbs.is_empty() {
            return Err(CoreError::shape("sbs", "(0, 2)", "(M_s, 2) with M_s >= 1"));
        }
        let flat: Vec<f64> = sbs.iter().flatten().copied().collect();
        ensure_finite("sbs", &flat)?;
        Ok(Topology { uav: Vector3::new(uav[0], uav[1], uav[2]), sbs })
    }

    pub fn len(&self) -> usize {
        self.sbs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sbs.is_empty()
    }

    fn offset(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.sbs[i][0], self.sbs[i][1], 0.0) - self.uav
    }

    /// Link lengths `L_i = |S_i - B|`, m.
    pub fn distances(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.offset(i).norm()).collect()
    }

    /// Unit vectors from the UAV to each SBS.
    pub fn directions(&self) -> Vec<Vector3<f64>> {
        (0..self.len()).map(|i| self.offset(i).normalize()).collect()
    }

    /// Elevation of the UAV seen from each SBS, `atan2(z_u, horizontal distance)`, degrees.
    pub fn elevations_deg(&self) -> Vec<f64> {
        (0..self.len())
            .map(|i| {
                let d = self.offset(i);
                self.uav.z.atan2(d.x.hypot(d.y)).to_degrees()
            })
            .collect()
    }

    /// The paper's spatial angles (docs/model.md#geometry), radians, row-major `M_s x M_s`: `(theta_x, theta_y)`.
    pub fn paper_angles(&self) -> (Vec<f64>, Vec<f64>) {
        let m = self.len();
        let z2 = self.uav.z * self.uav.z;
        let plane_angle = |ui: f64, uj: f64, gap: f64| -> f64 {
            // law of cosines in the (horizontal axis, z) plane
            let a2 = ui * ui + z2;
            let b2 = uj * uj + z2;
            let arg = (a2 + b2 - gap * gap) / (2.0 * (a2 * b2).sqrt());
            arg.clamp(-1.0, 1.0).acos()
        };
        let mut tx = vec![0.0; m * m];
        let mut ty = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                if i == j {
                    continue;
                }
                let (si, sj) = (self.sbs[i], self.sbs[j]);
                tx[i * m + j] = plane_angle(self.uav.x - si[0], self.uav.x - sj[0], si[0] - sj[0]);
                ty[i * m + j] = plane_angle(self.uav.y - si[1], self.uav.y - sj[1], si[1] - sj[1]);
            }
        }
        (tx, ty)
    }

    /// The 3-D angle between link directions `acos(u_i . u_j)`, radians, row-major.
    pub fn separation_angles(&self) -> Vec<f64> {
        let u = self.directions();
        let m = self.len();
        let mut out = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                if i != j {
                    out[i * m + j] = u[i].dot(&u[j]).clamp(-1.0, 1.0).acos();
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panel_frame_is_orthonormal_and_right_handed() {
        for u in [Vector3::new(0.3, -0.4, -0.8), Vector3::new(0.0, 0.0, -1.0), Vector3::new(1.0, 0.0, -1e-3)] {
            let u = u.normalize();
            let f = panel_frame(&u);
            assert!((f.x.norm() - 1.0).abs() < 1e-12);
            assert!((f.y.norm() - 1.0).abs() < 1e-12);
            assert!(f.x.dot(&f.y).abs() < 1e-12 && f.x.dot(&f.z).abs() < 1e-12);
            assert!((f.x.cross(&f.y) - f.z).norm() < 1e-12);
        }
    }

    #[test]
    fn paper_angles_of_collinear_sbs_equal_the_3d_angle() {
        // Both SBSs in the x-z plane through the UAV: the x-z plane angle is the true angle.
        let t = Topology::new([50.0, 40.0, 80.0], vec![[20.0, 40.0], [90.0, 40.0]]).unwrap();
        let (tx, ty) = t.paper_angles();
        let sep = t.separation_angles();
        assert!((tx[1] - sep[1]).abs() < 1e-12);
        assert!(ty[1].abs() < 1e-7);
        let expected = (30.0f64 / 80.0).atan() + (40.0f64 / 80.0).atan();
        assert!((sep[1] - expected).abs() < 1e-12);
    }

    #[test]
    fn rotation_is_orthogonal() {
        let r = body_rotation(0.1, -0.2);
        assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-14);
    }
}
