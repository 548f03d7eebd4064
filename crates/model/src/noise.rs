//! Seeded, band-limited random signals: the "white noise block at a sample rate" of
//! the thesis (section 4.5), made continuous by linear interpolation between random
//! knots drawn at the signal's bandwidth.
//!
//! Every source owns its own ChaCha8 stream, derived from the run seed and a fixed
//! stream id, so adding a source never shifts the numbers of another.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random signal bounded by `±amplitude`: knots drawn uniformly in
/// `[-amplitude, amplitude]` every `1/frequency` seconds, linearly interpolated.
///
/// `value(t)` must be called with non-decreasing `t` (it advances the knots); calling
/// it again with the same `t` returns the same value. Nothing is allocated.
#[derive(Debug, Clone)]
pub struct BandLimited {
    rng: ChaCha8Rng,
    amplitude: f64,
    frequency: f64,
    index: u64,
    left: f64,
    right: f64,
}

impl BandLimited {
    /// A new source. `amplitude == 0` or `frequency <= 0` gives a silent source.
    pub fn new(seed: u64, stream: u64, amplitude: f64, frequency: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let active = amplitude != 0.0 && frequency > 0.0;
        let (left, right) = if active {
            (
                amplitude * rng.random_range(-1.0..=1.0),
                amplitude * rng.random_range(-1.0..=1.0),
            )
        } else {
            (0.0, 0.0)
        };
        BandLimited {
            rng,
            amplitude: if active { amplitude } else { 0.0 },
            frequency,
            index: 0,
            left,
            right,
        }
    }

    /// The signal at time `t` (s, ≥ 0, non-decreasing across calls).
    #[inline]
    pub fn value(&mut self, t: f64) -> f64 {
        if self.amplitude == 0.0 {
            return 0.0;
        }
        let pos = t * self.frequency;
        // Advance knots until `pos` lies in [index, index + 1).
        while pos >= (self.index + 1) as f64 {
            self.index += 1;
            self.left = self.right;
            self.right = self.amplitude * self.rng.random_range(-1.0..=1.0);
        }
        let frac = pos - self.index as f64;
        self.left + (self.right - self.left) * frac
    }
}

/// Stream ids of the plant's random sources (fixed: part of the reproducibility
/// contract for a seed).
pub mod streams {
    /// Sensor noise: `SENSOR_BASE + 2·channel + {0: low, 1: high}`, channels 0..5.
    pub const SENSOR_BASE: u64 = 100;
    /// Disturbance: `DISTURBANCE_BASE + 2·axis + {0: fundamental, 1: variation}`,
    /// axes Fx, Fy, Fz, τx, τy.
    pub const DISTURBANCE_BASE: u64 = 200;
    /// Current noise: `CURRENT_BASE + channel`, channels 0..7 (six lateral, ΔI_P).
    pub const CURRENT_BASE: u64 = 300;
    /// Coefficient mismatch draws.
    pub const MISMATCH: u64 = 400;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_deterministic_and_continuous() {
        let mut a = BandLimited::new(7, 1, 3e-6, 500.0);
        let mut b = BandLimited::new(7, 1, 3e-6, 500.0);
        let mut c = BandLimited::new(7, 2, 3e-6, 500.0);
        let mut prev = a.value(0.0);
        let _ = b.value(0.0);
        let _ = c.value(0.0);
        let mut differs = false;
        let mut max = 0.0f64;
        for k in 1..100_000 {
            let t = k as f64 * 1e-5;
            let v = a.value(t);
            assert_eq!(v, b.value(t));
            differs |= v != c.value(t);
            assert!(v.abs() <= 3e-6);
            // slope bounded by 2·amplitude per knot interval
            assert!((v - prev).abs() <= 2.0 * 3e-6 * 500.0 * 1e-5 + 1e-18);
            max = max.max(v.abs());
            prev = v;
        }
        assert!(differs, "different streams must differ");
        assert!(max > 2e-6, "uses its range: max {max}");
    }

    #[test]
    fn silent_when_off() {
        let mut s = BandLimited::new(1, 1, 0.0, 25.0);
        assert_eq!(s.value(0.5), 0.0);
    }
}
