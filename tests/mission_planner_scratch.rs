#[path = "mission_planner.rs"] mod base; use base::*;
use asmkb::mission_planner::*; use asmkb::diag::Diagnostic;
#[test]
fn show() {
    let p = wrs();
    let t = std::time::Instant::now();
    let pl = plan(&p).unwrap();
    eprintln!("plan {:?}", t.elapsed());
    for s in &pl.steps { eprintln!("{} {:?} {:?}", s.index, s.kind, s.attachments); }
    eprintln!("levels {:?}", pl.levels);
    let t = std::time::Instant::now();
    let svg = pl.to_svg().unwrap();
    eprintln!("svg {:?} {}", t.elapsed(), svg.len());
    let pp = paper();
    eprintln!("{}", plan(&pp).unwrap().to_dot());
    for d in [vec![2usize], vec![0]] {
        let r = replan(&pp, &d).unwrap();
        eprintln!("{}", serde_json::to_string_pretty(&r.to_json()["contingency"]).unwrap());
        eprintln!("{}", r.to_dot());
    }
    let mut q = pp.clone(); q.attachments[1].alternative_approach = None;
    eprintln!("{}", Diagnostic::from(&replan(&q, &[0]).unwrap_err()));
    let mut q = pp.clone(); q.must_precede.push(precede(0, 1, "pB", 16));
    eprintln!("{}", Diagnostic::from(&plan(&q).unwrap_err()));
}
#[test]
fn dump_svg() {
    std::fs::write("/tmp/wrs.svg", plan(&wrs()).unwrap().to_svg().unwrap()).unwrap();
    std::fs::write("/tmp/paper.svg", replan(&paper(), &[2]).unwrap().to_svg().unwrap()).unwrap();
}
