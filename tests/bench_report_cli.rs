//! `asmkb bench-report` on a fake criterion folder laid out as criterion 0.8 writes it
//! (`DIR/scale_STAGE/N/new/{benchmark.json,estimates.json}`), with times t = c * n^1.5:
//! the table, the exponent, the charts (well-formed SVG) and the JSON; and the errors.

use std::path::Path;
use std::process::{Command, Output};

use quick_xml::Reader;
use quick_xml::events::Event;
use serde_json::{Value, json};

const SIZES: [usize; 4] = [10, 100, 1000, 10_000];

fn asmkb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .output()
        .expect("run asmkb")
}

/// One result folder as criterion 0.8 writes it; `ns` is the median, the mean is 10%
/// more.
fn write_result(root: &Path, group: &str, size: usize, ns: f64, which: &str) {
    let dir = root
        .join(group.replace('/', "_"))
        .join(size.to_string())
        .join(which);
    std::fs::create_dir_all(&dir).unwrap();
    let benchmark = json!({
        "group_id": group, "function_id": null, "value_str": size.to_string(),
        "throughput": null, "full_id": format!("{group}/{size}"),
        "directory_name": format!("{}/{size}", group.replace('/', "_")),
        "title": format!("{group}/{size}"),
    });
    let est = |v: f64| {
        json!({
            "confidence_interval": {"confidence_level": 0.95, "lower_bound": v * 0.9, "upper_bound": v * 1.1},
            "point_estimate": v, "standard_error": v * 0.01,
        })
    };
    let estimates = json!({
        "mean": est(ns * 1.1), "median": est(ns), "median_abs_dev": est(ns * 0.05),
        "slope": null, "std_dev": est(ns * 0.07),
    });
    std::fs::write(dir.join("benchmark.json"), benchmark.to_string()).unwrap();
    std::fs::write(dir.join("estimates.json"), estimates.to_string()).unwrap();
    std::fs::write(dir.join("sample.json"), "{}").unwrap();
}

/// `scale/load` at 1000 ns * n^1.5, `scale/tick` at 50 ns * n^1.5, plus a group that is
/// not a scale stage and stale `base/` results, both to be ignored.
fn fake_criterion(root: &Path) {
    for n in SIZES {
        let f = (n as f64).powf(1.5);
        write_result(root, "scale/load", n, 1000.0 * f, "new");
        write_result(root, "scale/load", n, 1.0, "base");
        write_result(root, "scale/tick", n, 50.0 * f, "new");
        write_result(root, "other/thing", n, 7.0, "new");
    }
    std::fs::create_dir_all(root.join("report")).unwrap();
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout.clone()).unwrap()
}

#[test]
fn table_with_the_fitted_exponent() {
    let tmp = tempfile::tempdir().unwrap();
    let crit = tmp.path().join("criterion");
    fake_criterion(&crit);
    let text = ok(&asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
    ]));
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "{text}");
    assert!(lines[0].starts_with("median"), "{text}");
    let head: Vec<&str> = lines[1].split_whitespace().collect();
    assert_eq!(
        head,
        [
            "stage", "10", "100", "1,000", "10,000", "exponent", "(>=", "1,000)"
        ]
    );
    // 1000 ns * n^1.5 in ms: 0.03162, 1.000, 31.62, 1000 (4 significant digits)
    let load: Vec<&str> = lines[2].split_whitespace().collect();
    assert_eq!(
        load,
        ["load", "0.03162", "1.000", "31.62", "1000", "1.50"],
        "{text}"
    );
    let tick: Vec<&str> = lines[3].split_whitespace().collect();
    assert_eq!(tick[0], "tick");
    assert_eq!(tick[5], "1.50");
    assert!(!text.contains("other"), "{text}");
    // the mean is 10% more
    let text = ok(&asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
        "--statistic",
        "mean",
    ]));
    assert!(text.starts_with("mean"), "{text}");
    assert!(text.contains(" 1.100 "), "{text}");
}

#[test]
fn json_has_the_stable_shape() {
    let tmp = tempfile::tempdir().unwrap();
    let crit = tmp.path().join("criterion");
    fake_criterion(&crit);
    let o = asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
        "--json",
    ]);
    let v: Value = serde_json::from_str(&ok(&o)).expect("JSON");
    assert_eq!(v["statistic"], "median");
    assert_eq!(v["fit_from"], 1000);
    let stages = v["stages"].as_array().unwrap();
    let names: Vec<&str> = stages
        .iter()
        .map(|s| s["stage"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["load", "tick"]);
    for s in stages {
        let mut keys: Vec<&String> = s.as_object().unwrap().keys().collect();
        keys.sort();
        assert_eq!(
            keys,
            ["exponent", "memory", "memory_exponent", "points", "stage"]
        );
        let e = s["exponent"].as_f64().unwrap();
        assert!((e - 1.5).abs() < 1e-9, "{e}");
        let pts = s["points"].as_array().unwrap();
        let parts: Vec<u64> = pts.iter().map(|p| p["parts"].as_u64().unwrap()).collect();
        assert_eq!(parts, [10, 100, 1000, 10_000]);
        for p in pts {
            assert_eq!(p.as_object().unwrap().len(), 2);
            assert!(p["seconds"].as_f64().unwrap() > 0.0);
        }
    }
    let load = &stages[0]["points"][2]["seconds"];
    assert!((load.as_f64().unwrap() - 1000.0 * 1000f64.powf(1.5) / 1e9).abs() < 1e-12);
    // with too few sizes from --fit-from up, the exponent is null
    let o = asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
        "--json",
        "--fit-from",
        "5000",
    ]);
    let v: Value = serde_json::from_str(&ok(&o)).unwrap();
    assert_eq!(v["stages"][0]["exponent"], Value::Null);
}

/// Parses the whole document; returns the root's name and the number of `circle`s.
fn parse_svg(text: &str) -> (String, usize) {
    let mut r = Reader::from_str(text);
    let (mut root, mut circles, mut depth) = (None, 0, 0i32);
    loop {
        match r.read_event().expect("well-formed XML") {
            Event::Start(e) => {
                depth += 1;
                let name = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                if name == "circle" {
                    circles += 1;
                }
                root.get_or_insert(name);
            }
            Event::Empty(e) => {
                let name = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                if name == "circle" {
                    circles += 1;
                }
                root.get_or_insert(name);
            }
            Event::End(_) => depth -= 1,
            Event::Eof => break,
            _ => {}
        }
    }
    assert_eq!(depth, 0, "every element is closed");
    (root.unwrap_or_default(), circles)
}

#[test]
fn one_well_formed_svg_per_stage() {
    let tmp = tempfile::tempdir().unwrap();
    let crit = tmp.path().join("criterion");
    fake_criterion(&crit);
    let out = tmp.path().join("charts/new");
    let o = asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    ok(&o);
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    files.sort();
    assert_eq!(files, ["load.svg", "tick.svg"]);
    for f in &files {
        let text = std::fs::read_to_string(out.join(f)).unwrap();
        let (root, circles) = parse_svg(&text);
        assert_eq!(root, "svg", "{f}");
        assert_eq!(circles, 4, "{f}: one point per size");
        assert!(text.contains("growth exponent 1.50"), "{f}");
        // decade ticks on both axes: 10 .. 10,000 parts; 1000 ns * n^1.5 spans 10 µs .. 1 s
        for label in [">10<", ">100<", ">1,000<", ">10,000<"] {
            assert!(text.contains(label), "{f}: {label}");
        }
    }
    let load = std::fs::read_to_string(out.join("load.svg")).unwrap();
    for label in [">10 µs<", ">1 ms<", ">1 s<"] {
        assert!(load.contains(label), "{label}");
    }
}

fn fails(args: &[&str]) -> String {
    let o = asmkb(args);
    assert_eq!(o.status.code(), Some(1), "{args:?}");
    assert!(o.stdout.is_empty());
    String::from_utf8(o.stderr).unwrap()
}

#[test]
fn a_missing_folder_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let err = fails(&["bench-report", "--criterion", missing.to_str().unwrap()]);
    assert!(err.contains("error[no-criterion-results]"), "{err}");
    assert!(err.contains(missing.to_str().unwrap()), "{err}");
    assert!(err.contains("does not exist"), "{err}");
    assert!(err.contains("cargo bench --bench scale"), "{err}");
}

#[test]
fn a_folder_without_scale_results_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    write_result(tmp.path(), "other/thing", 10, 5.0, "new");
    let err = fails(&["bench-report", "--criterion", tmp.path().to_str().unwrap()]);
    assert!(err.contains("error[no-criterion-results]"), "{err}");
    assert!(err.contains("scale/"), "{err}");
}

#[test]
fn malformed_estimates_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    fake_criterion(tmp.path());
    let bad = tmp.path().join("scale_load/1000/new/estimates.json");
    std::fs::write(&bad, "{\"mean\": {\"point_estimate\": 1.0,").unwrap();
    let out = tmp.path().join("charts");
    let err = fails(&[
        "bench-report",
        "--criterion",
        tmp.path().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains("error[malformed-criterion-json]"), "{err}");
    assert!(
        err.contains(&format!("{}:1:", bad.display())),
        "file:line:column first: {err}"
    );
    assert!(!out.exists(), "nothing written on error");
    // valid JSON without the estimate
    std::fs::write(&bad, "{\"mean\": {}}").unwrap();
    let err = fails(&["bench-report", "--criterion", tmp.path().to_str().unwrap()]);
    assert!(err.contains(bad.to_str().unwrap()), "{err}");
    assert!(err.contains("median.point_estimate"), "{err}");
}

#[test]
fn without_two_large_sizes_one_line_says_why_no_exponent() {
    let tmp = tempfile::tempdir().unwrap();
    let crit = tmp.path().join("criterion");
    for n in [10, 100, 1000] {
        write_result(&crit, "scale/load", n, 1000.0 * n as f64, "new");
    }
    let text = ok(&asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
    ]));
    let last = text.lines().last().unwrap();
    assert!(
        last.contains("-")
            && text.contains("no exponent for load: fewer than two sizes of at least 1,000 parts"),
        "{text}"
    );
    // with --fit-from 10 the same points give one
    let text = ok(&asmkb(&[
        "bench-report",
        "--criterion",
        crit.to_str().unwrap(),
        "--fit-from",
        "10",
    ]));
    assert!(!text.contains("no exponent"), "{text}");
    assert!(text.contains("  1.00"), "{text}");
}

#[test]
fn bench_defaults_give_an_exponent_and_small_sizes_say_why_not() {
    // the default sizes, as the help shows them
    let help = ok(&asmkb(&["bench", "--help"]));
    assert!(help.contains("[default: 1000,3000,10000]"), "{help}");
    // a quick run of two small sizes prints the table and the one line
    let o = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(["bench", "--sizes", "10,20", "--reps", "1", "--home"])
        .arg(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let text = ok(&o);
    let last = text.lines().last().unwrap();
    assert!(
        last.starts_with(
            "no growth exponent: it is fitted from sizes of at least 1000 parts and none was given"
        ),
        "{text}"
    );
    // the heap per stage, from the binary's counting allocator: loading the shipped KB
    // takes megabytes, and the 20-part mission's row says so
    assert!(text.contains("peak heap per stage"), "{text}");
    let row = text
        .lines()
        .skip_while(|l| !l.starts_with("peak heap"))
        .find(|l| l.trim_start().starts_with("20 "))
        .unwrap_or_else(|| panic!("no 20-part memory row in {text}"));
    let load_mb: f64 = row
        .split_whitespace()
        .nth(2)
        .unwrap()
        .trim_end_matches("MB")
        .parse()
        .unwrap();
    assert!(load_mb > 1.0, "{row}");
}

/// The scale bench's heap meter writes `memory.json` beside criterion's `new/`: the
/// report shows a memory table with its own exponent, and the JSON carries the points.
/// A malformed one is named, never skipped silently.
#[test]
fn memory_beside_the_times_gives_a_memory_table_and_exponent() {
    let dir = tempfile::tempdir().unwrap();
    let crit = dir.path().join("criterion");
    fake_criterion(&crit);
    // peak heap of scale/load grows as 2,000 bytes * n (exponent 1), tick's not given
    for n in SIZES {
        let size_dir = crit.join("scale_load").join(n.to_string());
        std::fs::write(
            size_dir.join("memory.json"),
            format!("{{\"peak_bytes\": {}, \"retained_bytes\": 0}}", 2000 * n),
        )
        .unwrap();
    }
    let c = crit.to_str().unwrap();
    let text = ok(&asmkb(&["bench-report", "--criterion", c]));
    let mem: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("peak heap of one call"))
        .collect();
    assert!(!mem.is_empty(), "no memory table in {text}");
    let load = mem.iter().find(|l| l.starts_with("load")).unwrap();
    assert!(
        load.contains("20.00"),
        "10,000 parts * 2,000 B = 20 MB: {load}"
    );
    assert!(load.trim_end().ends_with("1.00"), "{load}");
    let tick = mem.iter().find(|l| l.starts_with("tick")).unwrap();
    assert!(tick.trim_end().ends_with('-'), "{tick}");
    let v: Value =
        serde_json::from_str(&ok(&asmkb(&["bench-report", "--criterion", c, "--json"]))).unwrap();
    let load = &v["stages"][0];
    assert_eq!(load["stage"], "load");
    assert_eq!(load["memory"].as_array().unwrap().len(), 4);
    assert!((load["memory_exponent"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    assert!(v["stages"][1]["memory_exponent"].is_null());
    // a memory chart for the stage with memory, none for the other
    let out = dir.path().join("charts");
    let o = asmkb(&[
        "bench-report",
        "--criterion",
        c,
        "--out",
        out.to_str().unwrap(),
    ]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("wrote 3 charts"));
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    files.sort();
    assert_eq!(files, ["load.memory.svg", "load.svg", "tick.svg"]);
    let chart = std::fs::read_to_string(out.join("load.memory.svg")).unwrap();
    let (root, circles) = parse_svg(&chart);
    assert_eq!((root.as_str(), circles), ("svg", 4));
    assert!(chart.contains("memory growth exponent 1.00"), "{chart}");
    // 2,000 B * 10 .. 10,000 parts spans 20 kB .. 20 MB: decades 10 kB .. 100 MB
    for label in [
        ">10 kB<",
        ">1 MB<",
        ">100 MB<",
        "peak heap of one call",
        "20.00 MB",
    ] {
        assert!(chart.contains(label), "{label}");
    }
    // a broken memory.json is an error that names it
    std::fs::write(crit.join("scale_load").join("100").join("memory.json"), "{").unwrap();
    let err = fails(&["bench-report", "--criterion", c]);
    assert!(err.contains("memory.json"), "{err}");
}
