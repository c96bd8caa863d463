//! Parsers of the command-line values the binaries share (clap `value_parser`s), beside the
//! Zenoh arguments they flatten (`mission_net::ZenohArgs`). The bounds are the domain's where it
//! has one ([`mission::spec::limits`]), so a number is limited in one place.

use mission::spec::limits::MAX_DURATION_S;

/// The longest command-line duration in milliseconds: an hour (a timeout or period beyond that
/// is a typo).
const MAX_MILLIS: f64 = 3.6e6;

/// A command-line duration in seconds: a finite number in [0, 10⁶] (at most
/// [`MAX_DURATION_S`], the longest a mission may run; an hour-glass beyond that is a typo, and
/// a negative or infinite one would panic a clock).
pub fn seconds_arg(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if x.is_finite() && (0.0..=MAX_DURATION_S).contains(&x) {
        Ok(x)
    } else {
        Err(format!("{s}: must be a number of seconds in [0, {MAX_DURATION_S}]"))
    }
}

/// A command-line duration in milliseconds: a finite number in (0, 3.6 · 10⁶] (an hour).
pub fn millis_arg(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|_| format!("{s:?} is not a number of milliseconds"))?;
    if x.is_finite() && x > 0.0 && x <= MAX_MILLIS {
        Ok(x)
    } else {
        Err(format!("{s}: must be a number of milliseconds in (0, {MAX_MILLIS}]"))
    }
}

/// An agent's `--id`: a robot id or `auto`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdChoice {
    Fixed(u32),
    Auto,
}

/// `--id`: a number or `auto`.
pub fn id_arg(s: &str) -> Result<IdChoice, String> {
    if s == "auto" {
        return Ok(IdChoice::Auto);
    }
    s.parse().map(IdChoice::Fixed).map_err(|_| format!("{s:?} is neither a robot id (0, 1, …) nor `auto`"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The messages `mission`'s own parsers printed before they moved here, word for word.
    #[test]
    fn bounds_and_messages_are_the_documented_ones() {
        assert_eq!(seconds_arg("0"), Ok(0.0));
        assert_eq!(seconds_arg("1000000"), Ok(1.0e6));
        assert_eq!(seconds_arg("1000001").unwrap_err(), "1000001: must be a number of seconds in [0, 1000000]");
        assert_eq!(seconds_arg("-1").unwrap_err(), "-1: must be a number of seconds in [0, 1000000]");
        assert_eq!(seconds_arg("inf").unwrap_err(), "inf: must be a number of seconds in [0, 1000000]");
        assert_eq!(seconds_arg("x").unwrap_err(), "\"x\" is not a number of seconds");
        assert_eq!(millis_arg("3600000"), Ok(3.6e6));
        assert_eq!(millis_arg("0").unwrap_err(), "0: must be a number of milliseconds in (0, 3600000]");
        assert_eq!(millis_arg("3600001").unwrap_err(), "3600001: must be a number of milliseconds in (0, 3600000]");
        assert_eq!(millis_arg("ms").unwrap_err(), "\"ms\" is not a number of milliseconds");
        assert_eq!(id_arg("auto"), Ok(IdChoice::Auto));
        assert_eq!(id_arg("3"), Ok(IdChoice::Fixed(3)));
        assert_eq!(id_arg("-1").unwrap_err(), "\"-1\" is neither a robot id (0, 1, …) nor `auto`");
    }
}
