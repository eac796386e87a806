//! `asmkb bench-report`: turns criterion's results of `cargo bench --bench scale` into a
//! table of time against size per stage, the fitted growth exponents, and one log-log
//! SVG chart per stage (and, where the bench wrote `memory.json`, one of peak heap:
//! `STAGE.memory.svg`).
//!
//! Criterion 0.8 writes, for a benchmark `BenchmarkId::from_parameter(N)` of the group
//! `scale/STAGE`, the folder `DIR/scale_STAGE/N/new/` (the group's `/` made `_`) holding
//! `benchmark.json` (`group_id`, `function_id`, `value_str`, ...) and `estimates.json`
//! (`mean`, `median`, ... each with a `point_estimate` in nanoseconds). The report finds
//! every `new/benchmark.json` below DIR and takes the group and size from it, not from
//! the folder names.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::bench::log_log_fit;
use super::{Failure, write_atomically};
use crate::diag::{Diagnostic, Location};

/// The stages of `benches/scale.rs`, in pipeline order (other groups follow, sorted).
pub const SCALE_STAGES: &[&str] = &[
    "load",
    "rules",
    "order",
    "replan",
    "tasks",
    "bt",
    "xml_write",
    "xml_read",
    "tick",
];

/// Which of criterion's point estimates is reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Statistic {
    /// criterion's median of the samples (robust to a few slow ones).
    Median,
    /// criterion's mean of the samples.
    Mean,
}

impl Statistic {
    fn key(self) -> &'static str {
        match self {
            Statistic::Median => "median",
            Statistic::Mean => "mean",
        }
    }
}

pub struct Settings<'a> {
    /// criterion's output folder (`target/criterion`).
    pub criterion: &'a Path,
    /// Only groups whose id starts with this; the stage is the rest of the id.
    pub group_prefix: &'a str,
    pub statistic: Statistic,
    /// The exponent is fitted over the sizes >= this.
    pub fit_from: usize,
    /// Where the charts go.
    pub out: Option<&'a Path>,
    pub json: bool,
}

/// One stage's measurements: (parts, seconds), sorted by parts; and (parts, peak heap
/// bytes) where the bench wrote a `memory.json` beside criterion's results.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub stage: String,
    pub points: Vec<(usize, f64)>,
    pub memory: Vec<(usize, f64)>,
}

fn shown(p: &Path) -> String {
    p.display().to_string()
}

fn read_json(path: &Path) -> Result<Value, Diagnostic> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        Diagnostic::error("io", format!("cannot read {}: {e}", shown(path)))
            .at(Location::file_only(shown(path)))
            .hint("re-run `cargo bench --bench scale` to rewrite criterion's results")
    })?;
    serde_json::from_str(&text).map_err(|e| {
        Diagnostic::error(
            "malformed-criterion-json",
            format!("{} is not valid JSON: {e}", shown(path)),
        )
        .at(Location::new(shown(path), e.line(), e.column()))
        .hint("re-run `cargo bench --bench scale` to rewrite criterion's results")
    })
}

fn malformed(path: &Path, what: String) -> Diagnostic {
    Diagnostic::error(
        "malformed-criterion-json",
        format!("{}: {what}", shown(path)),
    )
    .at(Location::file_only(shown(path)))
    .hint("re-run `cargo bench --bench scale` to rewrite criterion's results")
}

/// Every `new/` folder holding a `benchmark.json` below `dir` (sorted; symbolic links
/// are not followed; criterion nests them at most three deep).
fn result_dirs(dir: &Path, depth: usize, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut subdirs: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .map(|e| e.path())
        .collect();
    subdirs.sort();
    for d in subdirs {
        if d.file_name().is_some_and(|n| n == "new") {
            if d.join("benchmark.json").is_file() {
                found.push(d);
            }
        } else if depth > 0 {
            result_dirs(&d, depth - 1, found);
        }
    }
}

/// Reads the results of the groups `prefix*` under `dir`, one series per stage, in
/// pipeline order.
pub fn collect(dir: &Path, prefix: &str, statistic: Statistic) -> Result<Vec<Series>, Failure> {
    if !dir.is_dir() {
        return Err(Diagnostic::error(
            "no-criterion-results",
            format!("criterion's result folder {} does not exist", shown(dir)),
        )
        .hint("run `cargo bench --bench scale` first, or pass --criterion DIR (criterion writes to TARGET_DIR/criterion)")
        .into());
    }
    let mut dirs = Vec::new();
    result_dirs(dir, 4, &mut dirs);
    let mut errors = Vec::new();
    let mut series: Vec<Series> = Vec::new();
    for d in dirs {
        let bpath = d.join("benchmark.json");
        let b = match read_json(&bpath) {
            Ok(b) => b,
            Err(e) => {
                errors.push(e);
                continue;
            }
        };
        let Some(group) = b.get("group_id").and_then(Value::as_str) else {
            errors.push(malformed(&bpath, "no `group_id` string".into()));
            continue;
        };
        let Some(rest) = group.strip_prefix(prefix) else {
            continue;
        };
        let stage = match b.get("function_id").and_then(Value::as_str) {
            Some(f) => format!("{rest}/{f}"),
            None => rest.to_string(),
        };
        let Some(parts) = b
            .get("value_str")
            .and_then(Value::as_str)
            .and_then(|v| v.parse::<usize>().ok())
        else {
            errors.push(malformed(
                &bpath,
                format!(
                    "`value_str` of group `{group}` is not a number of parts (use BenchmarkId::from_parameter(parts))"
                ),
            ));
            continue;
        };
        let epath = d.join("estimates.json");
        let e = match read_json(&epath) {
            Ok(e) => e,
            Err(e) => {
                errors.push(e);
                continue;
            }
        };
        let key = statistic.key();
        let Some(ns) = e
            .get(key)
            .and_then(|s| s.get("point_estimate"))
            .and_then(Value::as_f64)
            .filter(|v| v.is_finite() && *v >= 0.0)
        else {
            errors.push(malformed(
                &epath,
                format!("no `{key}.point_estimate` number of nanoseconds"),
            ));
            continue;
        };
        let seconds = ns / 1e9;
        // the heap meter's figure, beside `new/` (benches/scale.rs writes it)
        let mpath = d.parent().map(|p| p.join("memory.json"));
        let peak = match mpath.filter(|p| p.is_file()) {
            None => None,
            Some(p) => match read_json(&p) {
                Ok(v) => match v.get("peak_bytes").and_then(Value::as_f64) {
                    Some(b) if b.is_finite() && b >= 0.0 => Some(b),
                    _ => {
                        errors.push(malformed(&p, "no `peak_bytes` number".into()));
                        continue;
                    }
                },
                Err(e) => {
                    errors.push(e);
                    continue;
                }
            },
        };
        let s = match series.iter_mut().position(|s| s.stage == stage) {
            Some(i) => &mut series[i],
            None => {
                series.push(Series {
                    stage,
                    points: Vec::new(),
                    memory: Vec::new(),
                });
                series.last_mut().expect("just pushed")
            }
        };
        s.points.push((parts, seconds));
        if let Some(b) = peak {
            s.memory.push((parts, b));
        }
    }
    if !errors.is_empty() {
        return Err(Failure::Invalid(errors));
    }
    if series.is_empty() {
        return Err(Diagnostic::error(
            "no-criterion-results",
            format!(
                "no results of groups `{prefix}*` in {} (no `new/benchmark.json` of such a group)",
                shown(dir)
            ),
        )
        .hint("run `cargo bench --bench scale` first, or pass --group-prefix PREFIX")
        .into());
    }
    let rank = |s: &str| {
        SCALE_STAGES
            .iter()
            .position(|k| *k == s)
            .unwrap_or(SCALE_STAGES.len())
    };
    series.sort_by(|a, b| {
        rank(&a.stage)
            .cmp(&rank(&b.stage))
            .then(a.stage.cmp(&b.stage))
    });
    for s in &mut series {
        for v in [&mut s.points, &mut s.memory] {
            v.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            v.dedup_by_key(|p| p.0);
        }
    }
    Ok(series)
}

/// The growth exponent and intercept (of ln seconds on ln parts) from `from` parts up.
pub fn fit(s: &Series, from: usize) -> Option<(f64, f64)> {
    log_log_fit(s.points.iter().copied(), from)
}

/// The same fit for the stage's peak heap.
pub fn memory_fit(s: &Series, from: usize) -> Option<(f64, f64)> {
    log_log_fit(s.memory.iter().copied(), from)
}

/// Milliseconds with four significant digits (`20.16`, `0.0001400`).
fn ms(seconds: f64) -> String {
    let v = seconds * 1e3;
    if v <= 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (3 - v.log10().floor() as i32).clamp(0, 9) as usize;
    format!("{v:.decimals$}")
}

/// `1,000` for 1000.
fn grouped(n: usize) -> String {
    super::flags::thousands(n as u128)
}

/// A header of sizes, then one row per stage: its value at each size (`-` where none)
/// and the fitted exponent.
#[allow(clippy::too_many_arguments)]
fn grid<'a>(
    out: &mut String,
    series: &'a [Series],
    sizes: &[usize],
    width: usize,
    from: usize,
    values: impl Fn(&'a Series) -> &'a [(usize, f64)],
    cell: impl Fn(f64) -> String,
    fit: impl Fn(&Series, usize) -> Option<(f64, f64)>,
) {
    out.push_str(&format!("{:<width$}", "stage"));
    for n in sizes {
        out.push_str(&format!(" {:>12}", grouped(*n)));
    }
    out.push_str(&format!("  exponent (>= {})\n", grouped(from)));
    for s in series {
        out.push_str(&format!("{:<width$}", s.stage));
        for n in sizes {
            let c = values(s)
                .iter()
                .find(|p| p.0 == *n)
                .map(|p| cell(p.1))
                .unwrap_or_else(|| "-".into());
            out.push_str(&format!(" {c:>12}"));
        }
        match fit(s, from) {
            Some((e, _)) => out.push_str(&format!("  {e:.2}\n")),
            None => out.push_str("  -\n"),
        }
    }
}

/// The table: one row per stage, one column per size (milliseconds), and the exponent.
pub fn table(series: &[Series], from: usize, statistic: Statistic) -> String {
    let mut sizes: Vec<usize> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .collect();
    sizes.sort_unstable();
    sizes.dedup();
    let width = series
        .iter()
        .map(|s| s.stage.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let mut out = format!(
        "{} of criterion's estimates, milliseconds per call\n",
        statistic.key()
    );
    grid(
        &mut out,
        series,
        &sizes,
        width,
        from,
        |s| &s.points,
        ms,
        fit,
    );
    let missing: Vec<&str> = series
        .iter()
        .filter(|s| fit(s, from).is_none())
        .map(|s| s.stage.as_str())
        .collect();
    if !missing.is_empty() {
        out.push_str(&format!(
            "no exponent for {}: fewer than two sizes of at least {} parts (run the scale bench at 1000 and 10000, or lower --fit-from)\n",
            missing.join(", "),
            grouped(from)
        ));
    }
    if series.iter().any(|s| !s.memory.is_empty()) {
        out.push_str("peak heap of one call, MB (the bench's heap meter)\n");
        let mb = |b: f64| format!("{:.2}", b / 1e6);
        grid(
            &mut out,
            series,
            &sizes,
            width,
            from,
            |s| &s.memory,
            mb,
            memory_fit,
        );
    }
    out
}

/// The JSON report: `{"statistic", "fit_from", "stages": [{"stage", "points": [{"parts",
/// "seconds"}], "exponent", "memory": [{"parts", "peak_bytes"}], "memory_exponent"}]}`.
pub fn to_json(series: &[Series], from: usize, statistic: Statistic) -> Value {
    json!({
        "statistic": statistic.key(),
        "fit_from": from,
        "stages": series.iter().map(|s| json!({
            "stage": s.stage,
            "points": s.points.iter().map(|(n, t)| json!({"parts": n, "seconds": t})).collect::<Vec<_>>(),
            "exponent": fit(s, from).map(|f| f.0),
            "memory": s.memory.iter().map(|(n, b)| json!({"parts": n, "peak_bytes": b})).collect::<Vec<_>>(),
            "memory_exponent": memory_fit(s, from).map(|f| f.0),
        })).collect::<Vec<_>>(),
    })
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A decade of seconds as a label: `1 ms`, `100 µs`, `10 s`.
fn time_label(k: i32) -> String {
    let (unit, base) = match k {
        -9..=-7 => ("ns", -9),
        -6..=-4 => ("µs", -6),
        -3..=-1 => ("ms", -3),
        0..=2 => ("s", 0),
        _ => return format!("1e{k} s"),
    };
    format!("{} {unit}", 10_u64.pow((k - base) as u32))
}

fn decades(values: impl Iterator<Item = f64>) -> (i32, i32) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| *v > 0.0 && v.is_finite()) {
        lo = lo.min(v.log10());
        hi = hi.max(v.log10());
    }
    if !lo.is_finite() {
        return (0, 1);
    }
    let (lo, mut hi) = ((lo + 1e-9).floor() as i32, (hi - 1e-9).ceil() as i32);
    if hi <= lo {
        hi = lo + 1;
    }
    (lo, hi)
}

/// What a chart plots against parts: a stage's time per call, or its peak heap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Time,
    Memory,
}

impl Quantity {
    fn points(self, s: &Series) -> &[(usize, f64)] {
        match self {
            Quantity::Time => &s.points,
            Quantity::Memory => &s.memory,
        }
    }

    /// The label of the decade `10^k` on the value axis.
    fn decade(self, k: i32) -> String {
        match self {
            Quantity::Time => time_label(k),
            Quantity::Memory => bytes_label(k),
        }
    }

    fn axis(self) -> &'static str {
        match self {
            Quantity::Time => "time per call",
            Quantity::Memory => "peak heap of one call",
        }
    }

    /// The fitted law in the legend: `time ~ parts^1.02`.
    fn law(self) -> &'static str {
        match self {
            Quantity::Time => "time",
            Quantity::Memory => "heap",
        }
    }

    fn what(self) -> &'static str {
        match self {
            Quantity::Time => "growth exponent",
            Quantity::Memory => "memory growth exponent",
        }
    }

    /// A point's value in its tooltip.
    fn value(self, v: f64) -> String {
        match self {
            Quantity::Time => format!("{} ms", ms(v)),
            Quantity::Memory => format!("{:.2} MB", v / 1e6),
        }
    }
}

/// A decade of bytes as a label: `1 kB`, `100 MB`, `10 GB` (decimal units, as the
/// table's MB).
fn bytes_label(k: i32) -> String {
    let (unit, base) = match k {
        0..=2 => ("B", 0),
        3..=5 => ("kB", 3),
        6..=8 => ("MB", 6),
        9..=11 => ("GB", 9),
        _ => return format!("1e{k} B"),
    };
    format!("{} {unit}", 10_u64.pow((k - base) as u32))
}

/// One stage's chart of time against parts (see [`quantity_chart_svg`]).
pub fn chart_svg(title_prefix: &str, s: &Series, from: usize) -> String {
    quantity_chart_svg(title_prefix, s, from, Quantity::Time)
}

/// One stage's chart: `q` against parts on log-log axes with decade ticks, the points,
/// and the fitted line (over the sizes from `from` up) with its exponent in the title.
pub fn quantity_chart_svg(title_prefix: &str, s: &Series, from: usize, q: Quantity) -> String {
    let points = q.points(s);
    let (w, h) = (640.0, 420.0);
    let (l, r, t, b) = (80.0, 24.0, 48.0, 56.0);
    let (pw, ph) = (w - l - r, h - t - b);
    let fitted = log_log_fit(points.iter().copied(), from);
    let fit_range: Vec<usize> = points
        .iter()
        .map(|p| p.0)
        .filter(|&n| n >= from && n > 0)
        .collect();
    let line = fitted.and_then(|(slope, c)| {
        let (a, z) = (*fit_range.first()?, *fit_range.last()?);
        let y = |n: usize| (slope * (n as f64).ln() + c).exp();
        Some(((a, y(a)), (z, y(z))))
    });
    let (x0, x1) = decades(points.iter().map(|p| p.0 as f64));
    let (y0, y1) = decades(
        points
            .iter()
            .map(|p| p.1)
            .chain(line.iter().flat_map(|(p, q)| [p.1, q.1])),
    );
    let x = |n: f64| l + (n.log10() - x0 as f64) / (x1 - x0) as f64 * pw;
    let y = |v: f64| t + (1.0 - (v.log10() - y0 as f64) / (y1 - y0) as f64) * ph;
    let title = match fitted {
        Some((e, _)) => format!(
            "{title_prefix}{}: {} {e:.2} (fitted from {} parts)",
            s.stage,
            q.what(),
            grouped(from)
        ),
        None => format!(
            "{title_prefix}{}: {} - (fewer than two sizes from {} parts)",
            s.stage,
            q.what(),
            grouped(from)
        ),
    };
    let mut o = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n"
    );
    o += &format!("<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n");
    o += &format!(
        "<text x=\"{:.1}\" y=\"24\" text-anchor=\"middle\" font-size=\"14\">{}</text>\n",
        w / 2.0,
        esc(&title)
    );
    // decade grid, ticks and labels; minor ticks at 2..9 of each decade
    for k in x0..=x1 {
        let v = 10f64.powi(k);
        let px = x(v);
        o += &format!(
            "<line x1=\"{px:.1}\" y1=\"{t}\" x2=\"{px:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>\n<line x1=\"{px:.1}\" y1=\"{:.1}\" x2=\"{px:.1}\" y2=\"{:.1}\" stroke=\"#333\"/>\n<text x=\"{px:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\n",
            t + ph,
            t + ph,
            t + ph + 6.0,
            t + ph + 20.0,
            grouped(10_usize.pow(k.max(0) as u32))
        );
        if k < x1 {
            for m in 2..10 {
                let px = x(v * m as f64);
                o += &format!(
                    "<line x1=\"{px:.1}\" y1=\"{:.1}\" x2=\"{px:.1}\" y2=\"{:.1}\" stroke=\"#333\"/>\n",
                    t + ph,
                    t + ph + 3.0
                );
            }
        }
    }
    for k in y0..=y1 {
        let v = 10f64.powi(k);
        let py = y(v);
        o += &format!(
            "<line x1=\"{l}\" y1=\"{py:.1}\" x2=\"{:.1}\" y2=\"{py:.1}\" stroke=\"#ddd\"/>\n<line x1=\"{:.1}\" y1=\"{py:.1}\" x2=\"{l}\" y2=\"{py:.1}\" stroke=\"#333\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\n",
            l + pw,
            l - 6.0,
            l - 9.0,
            py + 4.0,
            esc(&q.decade(k))
        );
        if k < y1 {
            for m in 2..10 {
                let py = y(v * m as f64);
                o += &format!(
                    "<line x1=\"{:.1}\" y1=\"{py:.1}\" x2=\"{l}\" y2=\"{py:.1}\" stroke=\"#333\"/>\n",
                    l - 3.0
                );
            }
        }
    }
    o += &format!(
        "<rect x=\"{l}\" y=\"{t}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"#333\"/>\n"
    );
    o += &format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">parts</text>\n",
        l + pw / 2.0,
        h - 14.0
    );
    o += &format!(
        "<text x=\"18\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 18 {:.1})\">{}</text>\n",
        t + ph / 2.0,
        t + ph / 2.0,
        q.axis()
    );
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.0 > 0 && p.1 > 0.0)
        .map(|p| (x(p.0 as f64), y(p.1)))
        .collect();
    if pts.len() > 1 {
        let list: Vec<String> = pts.iter().map(|(a, b)| format!("{a:.1},{b:.1}")).collect();
        o += &format!(
            "<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1\" points=\"{}\"/>\n",
            list.join(" ")
        );
    }
    if let (Some(((a, ya), (z, yz))), Some((e, _))) = (line, fitted) {
        o += &format!(
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#d62728\" stroke-width=\"2\" stroke-dasharray=\"6 4\"/>\n",
            x(a as f64),
            y(ya),
            x(z as f64),
            y(yz)
        );
        o += &format!(
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#d62728\" stroke-width=\"2\" stroke-dasharray=\"6 4\"/>\n<text x=\"{:.1}\" y=\"{:.1}\">fit: {} ~ parts^{e:.2}</text>\n",
            l + 12.0,
            t + 16.0,
            l + 40.0,
            t + 16.0,
            l + 46.0,
            t + 20.0,
            q.law()
        );
    }
    for (p, (cx, cy)) in points.iter().filter(|p| p.0 > 0 && p.1 > 0.0).zip(&pts) {
        o += &format!(
            "<circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"4\" fill=\"#1f77b4\"><title>{} parts: {}</title></circle>\n",
            grouped(p.0),
            q.value(p.1)
        );
    }
    o += "</svg>\n";
    o
}

/// A stage name as a file name: letters, digits, `-` and `_` kept, the rest `_`.
fn file_stem(stage: &str) -> String {
    stage
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The file of a stage's time chart: `STAGE.svg`.
pub fn chart_file(stage: &str) -> String {
    format!("{}.svg", file_stem(stage))
}

/// The file of a stage's memory chart: `STAGE.memory.svg` beside `STAGE.svg`.
pub fn memory_chart_file(stage: &str) -> String {
    format!("{}.memory.svg", file_stem(stage))
}

pub fn cmd_bench_report(s: &Settings<'_>) -> Result<(), Failure> {
    let series = collect(s.criterion, s.group_prefix, s.statistic)?;
    if let Some(out) = s.out {
        std::fs::create_dir_all(out).map_err(|e| {
            Diagnostic::error("io", format!("cannot create {}: {e}", shown(out)))
                .hint("pass a writable folder with --out DIR")
        })?;
        let mut charts = series.len();
        for st in &series {
            let path = out.join(chart_file(&st.stage));
            write_atomically(&path, chart_svg(s.group_prefix, st, s.fit_from).as_bytes())?;
            if !st.memory.is_empty() {
                let chart = quantity_chart_svg(s.group_prefix, st, s.fit_from, Quantity::Memory);
                write_atomically(&out.join(memory_chart_file(&st.stage)), chart.as_bytes())?;
                charts += 1;
            }
        }
        if !s.json {
            eprintln!("wrote {charts} charts to {}", shown(out));
        }
    }
    if s.json {
        let v = to_json(&series, s.fit_from, s.statistic);
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        print!("{}", table(&series, s.fit_from, s.statistic));
    }
    Ok(())
}
