//! Value parsers of the numeric flags: every number is checked when the command line
//! is parsed, so an out-of-range value is a usage error (exit 2) whose message gives the
//! range, never a panic or an exhausted machine later. The ranges leave room for
//! 100,000-part missions (a generated one of 1,000,000 parts is allowed).

use std::ops::RangeInclusive;

/// The largest number of seconds a time limit takes (about 11.6 days); a larger one
/// would overflow the clock arithmetic.
pub const MAX_SECONDS: f64 = 1_000_000.0;

/// The largest `generate --parts` and `bench --sizes` value.
pub const MAX_PARTS: usize = 1_000_000;

/// The largest `generate --fasteners` (screws per tile): a stack-tile's holes take its
/// own screws and those of one tile on it.
pub const MAX_FASTENERS: usize = crate::generate::MAX_FASTENERS;

/// `1,000` for 1000 (help texts, errors and the bench tables).
pub(crate) fn thousands(n: u128) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn integer(s: &str, range: RangeInclusive<u128>) -> Result<u128, String> {
    let shown = || {
        format!(
            "expected a whole number from {} to {}",
            thousands(*range.start()),
            thousands(*range.end())
        )
    };
    let n: u128 = s.trim().replace('_', "").parse().map_err(|_| {
        format!(
            "`{}` is not a whole number; {}",
            crate::diag::escape(s),
            shown()
        )
    })?;
    if range.contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "{} is out of range; {}",
            crate::diag::escape(s.trim()),
            shown()
        ))
    }
}

macro_rules! count_parser {
    ($name:ident, $t:ty, $lo:expr, $hi:expr) => {
        pub fn $name(s: &str) -> Result<$t, String> {
            integer(s, ($lo as u128)..=($hi as u128)).map(|n| n as $t)
        }
    };
}

// facts during rule evaluation (0 is meaningless: nothing could be derived)
count_parser!(max_facts, usize, 1, 10_000_000_000u64);
count_parser!(max_tree_nodes, usize, 1, 1_000_000_000u64);
// 0 is allowed: a run stopped before its first tick (exit 3)
count_parser!(max_ticks, usize, 0, 1_000_000_000u64);
count_parser!(max_expansions, u64, 1, 1_000_000_000_000u64);
count_parser!(max_plan_depth, usize, 1, 100_000);
count_parser!(max_file_size, u64, 1, 1u64 << 36);
count_parser!(max_yaml_nodes, usize, 1, 1u64 << 36);
count_parser!(max_rows, u64, 1, 1_000_000_000_000u64);
count_parser!(parts, usize, 2, MAX_PARTS);
count_parser!(fasteners, usize, 0, MAX_FASTENERS);
count_parser!(trials, usize, 1, 100_000_000u64);
count_parser!(threads, usize, 1, 1024);
// root re-ticks of eval's `retry` arm
count_parser!(retry_limit, usize, 0, 1_000);
count_parser!(reps, usize, 1, 1000);
count_parser!(fit_from, usize, 0, MAX_PARTS);
// the server's bounds
count_parser!(max_body, usize, 1, 1u64 << 32);
count_parser!(max_missions, usize, 1, 100_000);
count_parser!(max_decisions, usize, 1, 10_000);

/// A time limit in seconds: a positive finite number up to [`MAX_SECONDS`].
pub fn seconds(s: &str) -> Result<f64, String> {
    let range = format!("expected a number of seconds above 0 and at most {MAX_SECONDS}");
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{}` is not a number; {range}", crate::diag::escape(s)))?;
    if x.is_finite() && x > 0.0 && x <= MAX_SECONDS {
        Ok(x)
    } else {
        Err(format!(
            "{} is out of range; {range}",
            crate::diag::escape(s.trim())
        ))
    }
}

/// A probability: a number from 0 to 1.
pub fn probability(s: &str) -> Result<f64, String> {
    let x: f64 = s.trim().parse().map_err(|_| {
        format!(
            "`{}` is not a number; expected a probability from 0 to 1",
            crate::diag::escape(s)
        )
    })?;
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!(
            "{} is out of range; expected a probability from 0 to 1",
            crate::diag::escape(s.trim())
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        assert!(max_facts("0").unwrap_err().contains("from 1 to"));
        assert_eq!(max_facts("1_000").unwrap(), 1000);
        assert!(parts("18446744073709551615").is_err());
        assert_eq!(parts("100000").unwrap(), 100_000);
        assert!(seconds("1e300").unwrap_err().contains("at most"));
        assert!(seconds("NaN").is_err());
        assert!(seconds("0").is_err());
        assert_eq!(seconds("0.5").unwrap(), 0.5);
        assert!(probability("1.5").is_err());
        assert_eq!(thousands(1_000_000), "1,000,000");
    }
}

/// `generate --shape`: how the tiles stack (the generator's [`Shape`], as a flag value).
///
/// [`Shape`]: crate::generate::Shape
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ShapeArg {
    /// Each tile on the previous one.
    Chain,
    /// A binary tree: tile i on tile (i-1)/2.
    Tree,
    /// Layers of about sqrt(n) tiles, each on a random tile of the layer below.
    Layered,
    /// Each tile on a random earlier tile.
    Random,
}

impl From<ShapeArg> for crate::generate::Shape {
    fn from(s: ShapeArg) -> Self {
        use crate::generate::Shape;
        match s {
            ShapeArg::Chain => Shape::Chain,
            ShapeArg::Tree => Shape::Tree,
            ShapeArg::Layered => Shape::Layered,
            ShapeArg::Random => Shape::Random,
        }
    }
}

/// `query --format`: a name (`table`, `json`, `srj`, `xml`, `csv`, `tsv`, `ttl`, `nt`,
/// `jsonld`, `rdf`) or a media type, as [`crate::kb::QueryFormat::parse`] reads it.
pub fn query_format(s: &str) -> Result<crate::kb::QueryFormat, String> {
    crate::kb::QueryFormat::parse(s)
}

/// `completions SHELL`: the shells clap_complete writes a script for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ShellArg {
    /// Bash (source it, or put it in ~/.local/share/bash-completion/completions/asmkb).
    Bash,
    /// Zsh (put it as `_asmkb` in a folder of your $fpath).
    Zsh,
    /// Fish (put it in ~/.config/fish/completions/asmkb.fish).
    Fish,
    /// Elvish (add it to ~/.config/elvish/rc.elv).
    Elvish,
    /// PowerShell (add it to your $PROFILE).
    Powershell,
}

impl From<ShellArg> for clap_complete::Shell {
    fn from(s: ShellArg) -> Self {
        use clap_complete::Shell;
        match s {
            ShellArg::Bash => Shell::Bash,
            ShellArg::Zsh => Shell::Zsh,
            ShellArg::Fish => Shell::Fish,
            ShellArg::Elvish => Shell::Elvish,
            ShellArg::Powershell => Shell::PowerShell,
        }
    }
}
