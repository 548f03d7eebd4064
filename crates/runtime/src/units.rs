//! Durations in config files and on the command line: seconds or a number with a
//! unit (`250ms`, `20s`, `5min`), and the `deserialize_with` helpers of the `_ms`
//! and `_us` fields (re-exported by [`crate::config`]).

use serde::{Deserialize, Serialize};

/// Parses a duration: plain seconds (`20`, `0.5`) or a number with a unit: `ns`,
/// `us`/`µs`, `ms`, `s`, `min`, `h` (`250ms`, `20s`, `5min`, `1.5h`). Returns
/// seconds; the caller checks the range.
pub fn parse_duration_s(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| {
            !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+' || c == 'e' || c == 'E')
        })
        .unwrap_or(t.len());
    // "1e3s" is a number then a unit; "5min" must not read the `m` as an exponent.
    let (num, unit) = t.split_at(split);
    let value: f64 = num.trim().parse().map_err(|_| {
        format!("`{text}` is not a duration: write seconds (20, 0.5) or a number with ns, us, ms, s, min or h (250ms, 20s, 5min, 1h)")
    })?;
    // Sub-second units divide (100 us is exactly 1e-4 s, not 100 × 1e-6).
    let s = match unit.trim() {
        "" | "s" => value,
        "ns" => value / 1e9,
        "us" | "µs" => value / 1e6,
        "ms" => value / 1e3,
        "min" => value * 60.0,
        "h" => value * 3600.0,
        other => {
            return Err(format!(
                "`{text}`: unknown unit `{other}` (use ns, us, ms, s, min or h)"
            ));
        }
    };
    if !s.is_finite() {
        Err(format!("`{text}` is not a finite duration"))
    } else if s < 0.0 {
        Err(format!("`{text}` is negative: a duration is 0 or more"))
    } else {
        Ok(s)
    }
}

/// A duration in a config file: plain seconds or a string with a unit (see
/// [`parse_duration_s`]); serialised as plain seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Seconds(pub f64);

impl<'de> Deserialize<'de> for Seconds {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Seconds;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("seconds, or a string such as \"20s\", \"5min\", \"1h\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Seconds, E> {
                Ok(Seconds(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Seconds, E> {
                Ok(Seconds(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Seconds, E> {
                Ok(Seconds(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Seconds, E> {
                parse_duration_s(v).map(Seconds).map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

/// A duration field kept as an integer count of a unit (`_ms`, `_us` fields): a
/// plain integer in that unit, or a string with a unit ("5s", "250ms", "1min"),
/// converted and rounded to the field's unit. Serialised as the plain integer.
struct InUnit {
    per_second: f64,
}

impl serde::de::Visitor<'_> for InUnit {
    type Value = u64;
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a whole number in the field's unit, or a string such as \"5s\" or \"250ms\"")
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<u64, E> {
        Ok(v)
    }
    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<u64, E> {
        u64::try_from(v).map_err(|_| E::custom(format!("{v}: a duration cannot be negative")))
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<u64, E> {
        let s = parse_duration_s(v).map_err(E::custom)?;
        let n = (s * self.per_second).round();
        if (0.0..=u64::MAX as f64).contains(&n) {
            Ok(n as u64)
        } else {
            Err(E::custom(format!("`{v}`: out of range")))
        }
    }
}

/// `deserialize_with` for `_ms` fields: an integer of ms, or "5s", "250ms", "1min".
pub fn de_ms<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    d.deserialize_any(InUnit { per_second: 1e3 })
}

/// `deserialize_with` for `_us` fields: an integer of µs, or "40us", "1ms".
pub fn de_us<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    d.deserialize_any(InUnit { per_second: 1e6 })
}
