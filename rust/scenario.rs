//! The parameter set of docs/model.md#defaults and its validation. Every check names the
//! field and the allowed range; the bindings surface the message unchanged.

use crate::antenna::MAX_ELEMENTS;
use crate::error::{CoreError, Result};

pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;
pub const BOLTZMANN: f64 = 1.380_649e-23;
/// Largest number of UAV antennas (and so of simultaneous SBSs) the core accepts.
pub const MAX_ANTENNAS: usize = 64;

/// Which geometry turns positions into pattern arguments (docs/model.md#geometry).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Geometry {
    /// Panel frames rotated by the fluctuation; direction cosines in 3-D.
    Exact3d,
    /// The paper's separable spatial angles (docs/model.md#geometry) plus the fluctuation.
    Paper,
}

impl Geometry {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "exact3d" => Ok(Geometry::Exact3d),
            "paper" => Ok(Geometry::Paper),
            other => Err(CoreError::out_of_range("geometry", format!("{other:?}"), "one of \"exact3d\", \"paper\"")),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Geometry::Exact3d => "exact3d",
            Geometry::Paper => "paper",
        }
    }
}

/// Every physical and mission parameter, in SI units unless the name says otherwise.
/// Per-antenna quantities have one entry per UAV antenna (`m_u` entries).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Elements per side of each UAV array `N_u,i`.
    pub n_uav: Vec<u32>,
    /// Elements per side of the SBS array `N_s,i` served by antenna i.
    pub n_sbs: Vec<u32>,
    /// Transmit power of each UAV antenna, W.
    pub pt_w: Vec<f64>,
    pub fc_hz: f64,
    pub sigma_theta_deg: f64,
    /// Power absorption coefficient K, 1/m.
    pub k_abs: f64,
    pub bandwidth_hz: f64,
    pub noise_figure_db: f64,
    pub temperature_k: f64,
    pub gamma_th_db: f64,
    pub los_a: f64,
    pub los_b: f64,
    /// Excess NLoS loss in dB; `None` = an NLoS link is blocked (SINR 0).
    pub nlos_loss_db: Option<f64>,
    pub p_out_th: f64,
    pub area_m: f64,
    pub h_min: f64,
    pub h_max: f64,
    pub v_max: f64,
    pub a_max: f64,
    pub dt: f64,
    pub m_u: usize,
    pub m_s_min: usize,
    pub m_d_max: usize,
    pub t_min: f64,
    pub t_max: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        let m_u = 6;
        Scenario {
            n_uav: vec![20; m_u],
            n_sbs: vec![20; m_u],
            pt_w: vec![0.01; m_u],
            fc_hz: 140e9,
            sigma_theta_deg: 2.0,
            k_abs: 2.13e-4,
            bandwidth_hz: 10e9,
            noise_figure_db: 10.0,
            temperature_k: 290.0,
            gamma_th_db: 5.0,
            los_a: 9.61,
            los_b: 0.16,
            nlos_loss_db: None,
            p_out_th: 0.1,
            area_m: 150.0,
            h_min: 30.0,
            h_max: 130.0,
            v_max: 8.0,
            a_max: 4.0,
            dt: 1.0,
            m_u,
            m_s_min: 3,
            m_d_max: 2,
            t_min: 20.0,
            t_max: 35.0,
        }
    }
}

fn check(field: &str, value: f64, ok: bool, allowed: &str) -> Result<()> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(CoreError::out_of_range(field, value, allowed))
    }
}

impl Scenario {
    /// Checks every field; the first violation is reported.
    pub fn validate(&self) -> Result<()> {
        if self.m_u < 1 || self.m_u > MAX_ANTENNAS {
            return Err(CoreError::out_of_range("m_u", self.m_u, &format!("an integer in [1, {MAX_ANTENNAS}]")));
        }
        for (field, len) in [("n_uav", self.n_uav.len()), ("n_sbs", self.n_sbs.len()), ("pt_w", self.pt_w.len())] {
            if len != self.m_u {
                return Err(CoreError::shape(
                    field,
                    format!("({len},)"),
                    &format!("a scalar or one entry per antenna, ({},)", self.m_u),
                ));
            }
        }
        for (field, values) in [("n_uav", &self.n_uav), ("n_sbs", &self.n_sbs)] {
            if let Some(v) = values.iter().find(|&&v| !(1..=MAX_ELEMENTS).contains(&v)) {
                return Err(CoreError::out_of_range(field, v, &format!("an integer in [1, {MAX_ELEMENTS}]")));
            }
        }
        for &p in &self.pt_w {
            check("pt_w", p, p > 0.0 && p <= 1e3, "(0, 1000] W")?;
        }
        check("fc_hz", self.fc_hz, (1e8..=1e13).contains(&self.fc_hz), "[1e8, 1e13] Hz")?;
        check("sigma_theta_deg", self.sigma_theta_deg, (0.0..=45.0).contains(&self.sigma_theta_deg), "[0, 45] deg")?;
        check("k_abs", self.k_abs, (0.0..=10.0).contains(&self.k_abs), "[0, 10] 1/m")?;
        check("bandwidth_hz", self.bandwidth_hz, self.bandwidth_hz > 0.0 && self.bandwidth_hz <= 1e13, "(0, 1e13] Hz")?;
        check("noise_figure_db", self.noise_figure_db, (0.0..=50.0).contains(&self.noise_figure_db), "[0, 50] dB")?;
        check(
            "temperature_k",
            self.temperature_k,
            self.temperature_k > 0.0 && self.temperature_k <= 1e4,
            "(0, 1e4] K",
        )?;
        check("gamma_th_db", self.gamma_th_db, (-50.0..=80.0).contains(&self.gamma_th_db), "[-50, 80] dB")?;
        check("los_a", self.los_a, self.los_a > 0.0 && self.los_a <= 100.0, "(0, 100]")?;
        check("los_b", self.los_b, self.los_b > 0.0 && self.los_b <= 10.0, "(0, 10]")?;
        if let Some(l) = self.nlos_loss_db {
            check("nlos_loss_db", l, (0.0..=200.0).contains(&l), "None (blocked) or [0, 200] dB")?;
        }
        check("p_out_th", self.p_out_th, self.p_out_th > 0.0 && self.p_out_th < 1.0, "(0, 1)")?;
        check("area_m", self.area_m, self.area_m > 0.0 && self.area_m <= 1e5, "(0, 1e5] m")?;
        check("h_min", self.h_min, self.h_min > 0.0 && self.h_min <= 1e4, "(0, 1e4] m")?;
        check(
            "h_max",
            self.h_max,
            self.h_max > self.h_min && self.h_max <= 1e4,
            &format!("({}, 1e4] m (above h_min)", self.h_min),
        )?;
        check("v_max", self.v_max, self.v_max > 0.0 && self.v_max <= 1e3, "(0, 1000] m/s")?;
        check("a_max", self.a_max, self.a_max > 0.0 && self.a_max <= 1e3, "(0, 1000] m/s^2")?;
        check("dt", self.dt, self.dt > 0.0 && self.dt <= 100.0, "(0, 100] s")?;
        if self.m_s_min < 1 || self.m_s_min > self.m_u {
            return Err(CoreError::out_of_range(
                "m_s_min",
                self.m_s_min,
                &format!("an integer in [1, m_u = {}]", self.m_u),
            ));
        }
        if self.m_d_max > self.m_u {
            return Err(CoreError::out_of_range(
                "m_d_max",
                self.m_d_max,
                &format!("an integer in [0, m_u = {}]", self.m_u),
            ));
        }
        check("t_min", self.t_min, self.t_min > 0.0 && self.t_min <= 1e6, "(0, 1e6] s")?;
        check(
            "t_max",
            self.t_max,
            self.t_max >= self.t_min && self.t_max <= 1e6,
            &format!("[t_min = {}, 1e6] s", self.t_min),
        )?;
        Ok(())
    }

    pub fn wavelength(&self) -> f64 {
        SPEED_OF_LIGHT / self.fc_hz
    }

    /// Thermal noise power `k_B T B 10^(NF/10)`, W.
    pub fn noise_power_w(&self) -> f64 {
        BOLTZMANN * self.temperature_k * self.bandwidth_hz * 10f64.powf(self.noise_figure_db / 10.0)
    }

    pub fn gamma_th(&self) -> f64 {
        10f64.powf(self.gamma_th_db / 10.0)
    }

    pub fn sigma_theta_rad(&self) -> f64 {
        self.sigma_theta_deg.to_radians()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_noise_is_minus_64_dbm() {
        let s = Scenario::default();
        s.validate().unwrap();
        let dbm = 10.0 * (s.noise_power_w() * 1e3).log10();
        assert!((dbm - (-63.98)).abs() < 0.01, "{dbm}");
    }

    #[test]
    fn validation_names_the_field() {
        let s = Scenario { h_max: 10.0, ..Scenario::default() };
        let msg = s.validate().unwrap_err().to_string();
        assert!(msg.contains("h_max"), "{msg}");
        let s = Scenario { n_uav: vec![0; 6], ..Scenario::default() };
        assert!(s.validate().unwrap_err().to_string().contains("n_uav"));
        let s = Scenario { fc_hz: f64::NAN, ..Scenario::default() };
        assert!(s.validate().unwrap_err().to_string().contains("fc_hz"));
    }
}
