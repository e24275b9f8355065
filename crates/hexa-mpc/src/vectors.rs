//! Comma-separated numbers on the command line: `--state 0,0,5,…` (or `--state=-0.5,…`).

/// A comma-separated list of numbers given as one command-line value.
#[derive(Debug, Clone, PartialEq)]
pub struct Numbers(pub Vec<f64>);

/// The clap value parser for [`Numbers`].
pub fn numbers(s: &str) -> Result<Numbers, String> {
    parse(s).map(Numbers)
}

/// Parses `a,b,c` into numbers; every entry must be a finite number.
pub fn parse(s: &str) -> Result<Vec<f64>, String> {
    if s.trim().is_empty() {
        return Err("empty list: give comma-separated numbers".into());
    }
    s.split(',')
        .enumerate()
        .map(|(i, p)| {
            let p = p.trim();
            let v: f64 = p
                .parse()
                .map_err(|_| format!("entry {} ({p:?}) is not a number", i + 1))?;
            if !v.is_finite() {
                return Err(format!("entry {} is {v}: must be finite", i + 1));
            }
            Ok(v)
        })
        .collect()
}

/// Checks the length of a parsed vector; `broadcast` lets one number stand for all.
pub fn sized<const N: usize>(name: &str, v: &[f64], broadcast: bool) -> anyhow::Result<[f64; N]> {
    if broadcast && v.len() == 1 {
        return Ok([v[0]; N]);
    }
    if v.len() != N {
        let one = if broadcast {
            " (or one number to broadcast)"
        } else {
            ""
        };
        anyhow::bail!("{name}: got {} numbers, expected {N}{one}", v.len());
    }
    Ok(std::array::from_fn(|i| v[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_refuses() {
        assert_eq!(parse("1,-2.5, 3e2").unwrap(), vec![1.0, -2.5, 300.0]);
        assert!(parse("1,,2").unwrap_err().contains("entry 2"));
        assert!(parse("nan").unwrap_err().contains("finite"));
        assert!(parse("inf,1").unwrap_err().contains("entry 1"));
        assert!(parse("").is_err());
        assert!(sized::<3>("--wind", &[1.0, 2.0], false)
            .unwrap_err()
            .to_string()
            .contains("expected 3"));
        assert_eq!(sized::<6>("--r", &[0.5], true).unwrap(), [0.5; 6]);
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;

    /// Seeded random strings from a hostile alphabet: the parser returns a value or an
    /// error, never panics, and every value it returns is finite.
    #[test]
    fn random_strings_never_panic() {
        const ALPHABET: &[&str] = &[
            "1", "-", ".", "e", ",", " ", "nan", "inf", "+", "x", "9", "0", "E", "_", "é", "\u{0}",
        ];
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = || {
            // SplitMix64: a dependency-free, seeded stream.
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        };
        for _ in 0..20_000 {
            let len = (next() % 12) as usize;
            let s: String = (0..len)
                .map(|_| ALPHABET[(next() % ALPHABET.len() as u64) as usize])
                .collect();
            if let Ok(v) = parse(&s) {
                assert!(v.iter().all(|x| x.is_finite()), "{s:?} -> {v:?}");
            }
        }
    }
}
