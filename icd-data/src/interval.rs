//! `START:END` time intervals in seconds (camera blackouts) as every command line writes them:
//! one parser and one rule — both numbers finite, `0 <= START < END`. It does not know which
//! option it parses; each command words its own message from [`IntervalError`].

/// Why a `START:END` interval was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IntervalError {
    /// No `:` between the two numbers.
    #[error("expected START:END (seconds)")]
    Format,
    /// The start or the end is not a number.
    #[error("bad {which}: {source}")]
    Number {
        /// `start` or `end`.
        which: &'static str,
        source: std::num::ParseFloatError,
    },
    /// Not `0 <= START < END` with both finite (NaN and infinity included).
    #[error("need 0 <= START < END, both finite")]
    Range,
}

/// Parses `START:END` (seconds; white space around each number is allowed).
pub fn parse_seconds_interval(s: &str) -> Result<(f64, f64), IntervalError> {
    let (a, b) = s.split_once(':').ok_or(IntervalError::Format)?;
    let number = |x: &str, which| {
        x.trim()
            .parse::<f64>()
            .map_err(|source| IntervalError::Number { which, source })
    };
    let (a, b) = (number(a, "start")?, number(b, "end")?);
    // Written so that NaN fails every comparison and is refused.
    if !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a) {
        return Err(IntervalError::Range);
    }
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_intervals_parse_with_white_space() {
        assert_eq!(parse_seconds_interval("20:25"), Ok((20.0, 25.0)));
        assert_eq!(parse_seconds_interval(" 0 : 4.5 "), Ok((0.0, 4.5)));
    }

    #[test]
    fn each_kind_of_bad_input_is_named() {
        assert_eq!(parse_seconds_interval("20-25"), Err(IntervalError::Format));
        assert!(matches!(
            parse_seconds_interval("x:3"),
            Err(IntervalError::Number { which: "start", .. })
        ));
        assert!(matches!(
            parse_seconds_interval("3:"),
            Err(IntervalError::Number { which: "end", .. })
        ));
        for s in ["5:3", "3:3", "-1:2", "5:inf", "nan:3", "1:nan"] {
            assert_eq!(parse_seconds_interval(s), Err(IntervalError::Range), "{s}");
        }
    }
}
