//! The BehaviorTree.CPP v4 XML reader and writer.

mod bt_common;

use asmkb::bt::{
    BehaviorTreeDoc, BtError, Node, NodeKind, NodeManifest, PortManifest, TreeDef, parse_xml,
    read_xml, write_xml,
};
use asmkb::diag::Diagnostic;
use bt_common::test_xml;
use proptest::prelude::*;

fn errors(xml: &str) -> Vec<BtError> {
    read_xml(xml).expect_err("the document must be rejected")
}

fn one(xml: &str) -> (String, usize, usize) {
    let e = errors(xml);
    let p = e[0].pos().expect("located");
    (e[0].code().to_string(), p.line, p.column)
}

#[test]
fn malformed_xml_is_located() {
    let xml = "<root BTCPP_format=\"4\">\n  <BehaviorTree ID=\"Main\">\n    <Sequence>\n      <A/>\n    </Fallback>\n  </BehaviorTree>\n</root>\n";
    let (code, line, _) = one(xml);
    assert_eq!((code.as_str(), line), ("bt-xml", 5));
    let (code, line, _) =
        one("<root BTCPP_format=\"4\">\n  <BehaviorTree ID=\"Main\">\n    <A x=\"1\" x=\"2\"/>");
    assert_eq!((code.as_str(), line), ("bt-xml", 3));
    let (code, _, _) = one("<root BTCPP_format=\"4\"><BehaviorTree ID=\"M\"><A/></BehaviorTree>");
    assert_eq!(code, "bt-xml");
    let (code, line, _) = one("<root BTCPP_format=\"3\">\n</root>");
    assert_eq!((code.as_str(), line), ("bt-structure", 1));
}

#[test]
fn unknown_nodes_and_missing_ports_are_located_with_a_suggestion() {
    let xml = test_xml(
        "  <BehaviorTree ID=\"Main\">\n    <Sequence>\n      <Sequense/>\n      <RetryUntilSuccessful>\n        <A/>\n      </RetryUntilSuccessful>\n      <A bogus=\"1\"/>\n      <Repeat num_cycles=\"many\"><A/></Repeat>\n      <Inverter><A/><B/></Inverter>\n      <SubTree ID=\"Nowhere\"/>\n    </Sequence>\n  </BehaviorTree>",
    );
    let e = errors(&xml);
    let got: Vec<(&str, usize)> = e
        .iter()
        .map(|e| (e.code(), e.pos().unwrap().line))
        .collect();
    assert_eq!(
        got,
        [
            ("bt-unknown-node", 5),
            ("bt-missing-port", 6),
            ("bt-unknown-port", 9),
            ("bt-bad-port-value", 10),
            ("bt-child-count", 11),
            ("bt-unknown-tree", 12),
        ]
    );
    let d = Diagnostic::from(&e[0]);
    assert_eq!(d.code, "bt-unknown-node");
    assert!(d.hint.unwrap().contains("Sequence"));
    let d = e[1].to_diagnostic("trees/pick.xml");
    assert_eq!(d.location.unwrap().to_string(), "trees/pick.xml:6:7");
    assert!(d.message.contains("num_attempts"));
}

#[test]
fn doctype_and_entities_are_refused() {
    let xml = "<?xml version=\"1.0\"?>\n<!DOCTYPE lolz [<!ENTITY lol \"lol\">]>\n<root BTCPP_format=\"4\"/>";
    let (code, line, _) = one(xml);
    assert_eq!((code.as_str(), line), ("bt-doctype", 2));
    let xml = "<root BTCPP_format=\"4\">\n  <BehaviorTree ID=\"Main\">\n    <A key=\"&lol;\"/>\n  </BehaviorTree>\n</root>";
    let (code, line, _) = one(xml);
    assert_eq!((code.as_str(), line), ("bt-doctype", 3));
    // predefined entities and character references are fine
    let ok = test_xml("  <BehaviorTree ID=\"Main\"><A key=\"&lt;&#65;&amp;\"/></BehaviorTree>");
    let doc = read_xml(&ok).unwrap();
    assert_eq!(doc.trees[0].root.attr("key"), Some("<A&"));
}

#[test]
fn deep_nesting_is_bounded_without_recursion() {
    let depth = 100_000;
    let mut xml = String::from("<root BTCPP_format=\"4\">\n<BehaviorTree ID=\"Main\">\n");
    for _ in 0..depth {
        xml.push_str("<Inverter>");
    }
    xml.push_str("<A/>");
    for _ in 0..depth {
        xml.push_str("</Inverter>");
    }
    xml.push_str("\n</BehaviorTree>\n</root>\n");
    let (code, line, col) = one(&xml);
    assert_eq!((code.as_str(), line), ("bt-too-deep", 3));
    assert!(col > 1000, "{col}");
}

#[test]
fn explicit_action_form_reads_as_the_compact_form() {
    let a = read_xml(&test_xml(
        "  <BehaviorTree ID=\"Main\"><Action ID=\"A\" key=\"x\"/></BehaviorTree>",
    ))
    .unwrap();
    let b = read_xml(&test_xml(
        "  <BehaviorTree ID=\"Main\"><A key=\"x\"/></BehaviorTree>",
    ))
    .unwrap();
    assert_eq!(a, b);
}

/// The writer reserves the text once: a large tree's XML neither outgrows the
/// reservation (a doubled buffer) nor is reserved much larger than it is.
#[test]
fn a_large_tree_is_written_into_one_reservation() {
    let leaves: Vec<Node> = (0..10_000)
        .map(|i| {
            Node::leaf(
                "MoveArm",
                [
                    ("arm", if i % 2 == 0 { "left" } else { "right" }.to_string()),
                    ("target", format!("station-{i}")),
                    ("pose", "{grasp_pose}".to_string()),
                ],
            )
        })
        .collect();
    let nested = Node::sequence(vec![Node::fallback(leaves), Node::new("AlwaysSuccess")]);
    let doc = BehaviorTreeDoc {
        main_tree: "Main".into(),
        trees: vec![TreeDef {
            id: "Main".into(),
            root: Node::sequence(vec![nested]),
            at: None,
        }],
        models: Vec::new(),
    };
    let xml = write_xml(&doc);
    assert!(xml.len() > 500_000, "{} bytes", xml.len());
    assert!(
        xml.capacity() >= xml.len() && xml.capacity() <= xml.len() + xml.len() / 10,
        "{} bytes in a reservation of {}",
        xml.len(),
        xml.capacity()
    );
}

#[test]
fn a_fixture_reads_and_writes_back_identically() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/bt/paper-example.xml"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let doc = read_xml(&text).unwrap();
    assert_eq!(write_xml(&doc), text);
}

fn ident() -> impl Strategy<Value = String> {
    "[A-Za-z][A-Za-z0-9_]{0,8}"
}

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        "[ -~]{0,12}",
        "\\{[a-z]{1,5}\\}",
        "[\\t\\n\\r a-z&<>\"']{0,8}",
        "[αβγ→ü ]{0,4}",
    ]
}

fn node(models: Vec<String>) -> impl Strategy<Value = Node> {
    let leaf = (
        proptest::sample::select(models),
        proptest::collection::vec(("k[a-z]{0,3}", value()), 0..3),
    )
        .prop_map(|(id, attrs)| {
            let mut n = Node::new(&id);
            for (k, v) in attrs {
                if n.attr(&k).is_none() {
                    n.attrs.push((k.into(), v.into()));
                }
            }
            n
        });
    leaf.prop_recursive(6, 64, 4, |inner| {
        (
            proptest::sample::select(vec![
                "Sequence",
                "Fallback",
                "ReactiveSequence",
                "Inverter",
                "Parallel",
            ]),
            proptest::collection::vec(inner, 1..4),
            proptest::option::of(value()),
        )
            .prop_map(|(id, children, name)| {
                let mut n = Node::new(id);
                if id == "Inverter" {
                    n.children = vec![children[0].clone()];
                } else {
                    n.children = children;
                }
                if let Some(name) = name {
                    n = n.named(&name);
                }
                n
            })
    })
}

fn doc() -> impl Strategy<Value = BehaviorTreeDoc> {
    proptest::collection::btree_set(ident(), 1..4).prop_flat_map(|ids| {
        let ids: Vec<String> = ids.into_iter().collect();
        let models: Vec<NodeManifest> = ids
            .iter()
            .map(|id| {
                NodeManifest::new(
                    id,
                    NodeKind::Action,
                    vec![PortManifest::input("ka", "std::string", "a port & <more>")],
                )
            })
            .collect();
        proptest::collection::vec(node(ids.clone()), 1..3).prop_map(move |roots| BehaviorTreeDoc {
            main_tree: "T0".into(),
            trees: roots
                .into_iter()
                .enumerate()
                .map(|(i, root)| TreeDef {
                    id: format!("T{i}"),
                    root,
                    at: None,
                })
                .collect(),
            models: models.clone(),
        })
    })
}

proptest! {
    #[test]
    fn write_read_write_is_identical(d in doc()) {
        let first = write_xml(&d);
        let back = parse_xml(&first).map_err(|e| TestCaseError::fail(format!("{e}\n{first}")))?;
        prop_assert_eq!(&back, &d);
        prop_assert_eq!(write_xml(&back), first);
    }
}
