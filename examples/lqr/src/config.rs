//! The LQR controller's `[custom.lqr]` settings: weights and the estimator.

use super::*;

/// Weights of the translational design (x, y, z), as Bryson scales: each weight is
/// `1 / scale²`. A scale of `inf` (TOML `inf`) puts no weight on that state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TranslationWeights {
    /// Acceptable position error, m. Default 0.0005 (0.5 mm).
    pub error_m: f64,
    /// Acceptable velocity, m/s. Default 0.04.
    pub velocity_m_s: f64,
    /// Acceptable integral of the position error, m·s. Default 0.00002.
    pub integral_m_s: f64,
    /// Acceptable control force, N. Default 80 (a quarter of the 2 m g limit).
    pub force_n: f64,
}

impl Default for TranslationWeights {
    fn default() -> Self {
        TranslationWeights {
            error_m: 5e-4,
            velocity_m_s: 0.04,
            integral_m_s: 2e-5,
            force_n: 80.0,
        }
    }
}

/// Weights of the tilt design (θx, θy together), as Bryson scales: each weight is
/// `1 / scale²`. A scale of `inf` puts no weight on that state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TiltWeights {
    /// Acceptable tilt error, rad. Default 0.002.
    pub error_rad: f64,
    /// Acceptable tilt rate, rad/s. Default 0.2.
    pub rate_rad_s: f64,
    /// Acceptable integral of the tilt error, rad·s. Default 0.00004.
    pub integral_rad_s: f64,
    /// Acceptable control torque, N·m. Default 40 (a quarter of the m g limit).
    pub torque_nm: f64,
}

impl Default for TiltWeights {
    fn default() -> Self {
        TiltWeights {
            error_rad: 2e-3,
            rate_rad_s: 0.2,
            integral_rad_s: 4e-5,
            torque_nm: 40.0,
        }
    }
}

/// Noise model of the observers (steady-state Kalman filters). Only the ratios
/// matter: they set how fast the observers follow the sensors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Standard deviation of the position measurement (x, y, z), m. Default 1e-6.
    pub position_noise_m: f64,
    /// Standard deviation of the change of the disturbance force in one control
    /// period (random walk), N. Default 2.
    pub force_noise_n: f64,
    /// Standard deviation of the tilt measurement (θx, θy), rad. Default 3e-6.
    pub tilt_noise_rad: f64,
    /// Standard deviation of the change of the disturbance torque in one control
    /// period (random walk), N·m. Default 1.
    pub torque_noise_nm: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            position_noise_m: 1e-6,
            force_noise_n: 2.0,
            tilt_noise_rad: 3e-6,
            torque_noise_nm: 1.0,
        }
    }
}

/// The optional `[custom.lqr]` table of a run config (`maglev run` passes `[custom]`
/// through to the controller unchanged). Every key has a default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LqrConfig {
    /// Rotor speed the tilt model is designed at, rpm. Default 1000 (the speed of
    /// every thesis scenario except the 100 rpm gyroscopic demonstration).
    pub rotor_speed_rpm: f64,
    /// Cancel the gyroscopic coupling of the difference between the measured rotor
    /// speed and the design speed (Eq. 14 terms with the estimated tilt rates).
    /// Default true.
    pub speed_compensation: bool,
    /// Translational weights (x, y, z).
    pub position: TranslationWeights,
    /// Tilt weights (θx, θy).
    pub tilt: TiltWeights,
    /// Observer noise model.
    pub estimator: EstimatorConfig,
}

impl Default for LqrConfig {
    fn default() -> Self {
        LqrConfig {
            rotor_speed_rpm: 1000.0,
            speed_compensation: true,
            position: TranslationWeights::default(),
            tilt: TiltWeights::default(),
            estimator: EstimatorConfig::default(),
        }
    }
}

impl LqrConfig {
    /// Reads the `lqr` table inside `table` (a run config's `[custom]`, or a file with
    /// an `[lqr]` table; defaults without one).
    pub fn from_table(table: &toml::Table) -> Result<Self, LqrError> {
        match table.get("lqr") {
            None => Ok(LqrConfig::default()),
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| LqrError::InvalidConfig(e.message().to_string())),
        }
    }
}
