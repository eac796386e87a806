//! The plan and tree pictures of both examples: rendered to PNG by resvg, each side
//! within bounds (far below the former 20,904 px plan and 88,947 px tree, and below
//! the 16,384 px cairo and most viewers accept), no text under 10 px at 100 % zoom,
//! and the content a reader needs (what each step adds; each tree once; node kinds).

use std::path::Path;

mod common;
use common::asmkb;

const EXAMPLES: [&str; 2] = ["paper-example", "wrs2020-belt-drive"];

/// Renders `svg` to a pixmap and returns its size.
fn render(svg: &str) -> (u32, u32) {
    let opt = resvg::usvg::Options::default();
    let tree = resvg::usvg::Tree::from_str(svg, &opt, &resvg::usvg::Resolvers::default())
        .expect("a valid SVG");
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .expect("a pixmap of the picture's size");
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    // something was drawn: not every pixel is transparent or white
    assert!(
        pixmap
            .pixels()
            .iter()
            .any(|p| p.alpha() == 255 && (p.red() < 200 || p.blue() < 200)),
        "the picture is blank"
    );
    (pixmap.width(), pixmap.height())
}

/// Every `font-size="N"` of the SVG.
fn font_sizes(svg: &str) -> Vec<f64> {
    svg.split("font-size=\"")
        .skip(1)
        .map(|s| s[..s.find('"').unwrap()].parse().expect("a number"))
        .collect()
}

/// The text of every `<text>` element.
fn texts(svg: &str) -> Vec<&str> {
    svg.split("<text ")
        .skip(1)
        .map(|s| {
            let a = s.find('>').unwrap() + 1;
            &s[a..a + s[a..].find("</text>").unwrap()]
        })
        .collect()
}

fn draw(args: &[&str], out: &Path) -> String {
    let mut a = args.to_vec();
    a.extend(["--svg", out.to_str().unwrap()]);
    let o = asmkb(&a);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_to_string(out).expect("the picture was written")
}

fn check_bounds(name: &str, svg: &str, max_w: u32, max_h: u32) {
    let (w, h) = render(svg);
    assert!(w <= max_w && h <= max_h, "{name}: {w} x {h} px");
    assert!(w <= 16_384 && h <= 16_384, "{name}: {w} x {h} px");
    let sizes = font_sizes(svg);
    assert!(!sizes.is_empty(), "{name}: no font size given");
    let least = sizes.iter().copied().fold(f64::MAX, f64::min);
    assert!(least >= 10.0, "{name}: text of {least} px");
}

#[test]
fn plan_pictures_are_bounded_and_show_what_each_step_adds() {
    let dir = tempfile::tempdir().unwrap();
    for m in EXAMPLES {
        let mission = format!("examples/{m}.yaml");
        let svg = draw(&["plan", &mission], &dir.path().join(format!("{m}.svg")));
        check_bounds(m, &svg, 2_600, 2_600);
        let t = texts(&svg);
        // a box lists the step's attachments and parts, never the growing subassembly
        assert!(!svg.contains("+pC+"), "{m}: a subassembly is drawn");
        assert!(
            t.iter().all(|l| l.matches(", ").count() < 6),
            "{m}: a line of more than six names: {t:?}"
        );
        // links are labelled
        assert!(
            t.iter().any(|l| l.contains("blocked-by")),
            "{m}: no link label"
        );
    }
    let svg = std::fs::read_to_string(dir.path().join("wrs2020-belt-drive.svg")).unwrap();
    let t = texts(&svg);
    assert!(t.contains(&"0 attach"), "{t:?}");
    assert!(t.contains(&"motor_plate_on_base"), "{t:?}");
    assert!(t.contains(&"parts: base, motor_plate"), "{t:?}");
    assert!(t.contains(&"28 attach"), "{t:?}");
    // the last step adds the belt to the pulleys, it does not list 34 parts
    assert!(t.contains(&"belt_on_pulleys"), "{t:?}");
    assert!(
        !t.iter()
            .any(|l| l.contains("screw_bh1") && l.contains("belt"))
    );
}

#[test]
fn tree_pictures_are_bounded_and_draw_every_tree_once() {
    let dir = tempfile::tempdir().unwrap();
    for m in EXAMPLES {
        let mission = format!("examples/{m}.yaml");
        let xml = dir.path().join(format!("{m}.xml"));
        let svg = draw(
            &["bt", &mission, "-o", xml.to_str().unwrap()],
            &dir.path().join(format!("{m}.svg")),
        );
        check_bounds(m, &svg, 8_192, 8_192);
        let t = texts(&svg);
        let doc = asmkb::bt::read_xml(&std::fs::read_to_string(&xml).unwrap())
            .expect("the tree reads back");
        for tree in &doc.trees {
            let heads = t
                .iter()
                .filter(|l| {
                    l.starts_with(&format!("tree {}:", tree.id))
                        || l.starts_with(&format!("main tree {}:", tree.id))
                })
                .count();
            assert_eq!(heads, 1, "{m}: tree {} drawn {heads} times", tree.id);
        }
        // node kinds as BT users know them: sequence and fallback symbols, decorators
        // as hexagons, conditions as ellipses (stadiums), a legend
        assert!(t.iter().any(|l| l.starts_with("→  attach")), "{m}");
        assert!(t.iter().any(|l| l.starts_with("?  attach")), "{m}");
        assert!(svg.contains("<polygon"), "{m}: no decorator drawn");
        assert!(svg.contains("rx=\"11\""), "{m}: no condition drawn");
        assert!(t.contains(&"condition") && t.contains(&"decorator"), "{m}");
    }
}
