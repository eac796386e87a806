//! The synthesized XML follows BehaviorTree.CPP 4's conventions: ports have the names
//! of the parameters they carry (never `arg1`), what is asmkb's own metadata (a
//! condition's semantics, what a numbered SubTree variant is a variant of) is in the
//! models' `<MetadataFields>`, not in attributes BT.CPP does not define, and it reads
//! back as it was written.

use std::path::PathBuf;
use std::process::Command;

use asmkb::bt::manifest::NodeKind;
use asmkb::bt::xml::read_xml;

fn tree(example: &str) -> String {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .arg("bt")
        .arg(root.join("examples").join(example))
        .env("ASMKB_HOME", &root)
        .output()
        .expect("asmkb bt runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 XML")
}

#[test]
fn ports_are_named_after_their_parameters() {
    for ex in ["paper-example.yaml", "wrs2020-belt-drive.yaml"] {
        let xml = tree(ex);
        let doc = read_xml(&xml).expect("the tree reads back");
        let mut positional = Vec::new();
        for t in &doc.trees {
            t.root.walk(&mut |n| {
                for (k, _) in &n.attrs {
                    let rest = k.strip_prefix("arg");
                    if rest.is_some_and(|r| !r.is_empty() && r.chars().all(|c| c.is_ascii_digit()))
                    {
                        positional.push(format!("{} {k}", n.id));
                    }
                }
            });
        }
        assert!(
            positional.is_empty(),
            "{ex}: positional ports {positional:?}"
        );
        // the step guards name the attachment they check
        assert!(xml.contains("<IsAttached attachment=\""), "{ex}");
    }
}

#[test]
fn asmkb_metadata_is_in_metadata_fields_and_reads_back() {
    let xml = tree("paper-example.yaml");
    let on_model = xml
        .lines()
        .map(str::trim_start)
        .filter(|l| l.starts_with("<Condition") || l.starts_with("<Action"))
        .any(|l| l.contains("semantics="));
    assert!(!on_model, "no semantics attribute on a model element");
    assert!(xml.contains("<Metadata semantics=\"attached(?attachment)\"/>"));
    let doc = read_xml(&xml).expect("the tree reads back");
    let conditions: Vec<_> = doc
        .models
        .iter()
        .filter(|m| m.kind == NodeKind::Condition)
        .collect();
    assert!(!conditions.is_empty());
    for m in &conditions {
        assert!(
            m.semantics.is_some(),
            "{} lost its semantics on the way back",
            m.id
        );
    }
    // written, read and written again: the same text
    assert_eq!(asmkb::bt::write_xml(&doc), xml);
}

#[test]
fn numbered_subtree_variants_say_what_they_are() {
    let doc = read_xml(&tree("paper-example.yaml")).expect("the tree reads back");
    let variants: Vec<_> = doc
        .models
        .iter()
        .filter(|m| m.kind == NodeKind::SubTree)
        .filter(|m| {
            m.id.rsplit_once('_')
                .is_some_and(|(base, n)| n.parse::<u32>().is_ok() && doc.tree(base).is_some())
        })
        .collect();
    assert!(
        !variants.is_empty(),
        "the paper example has numbered variants"
    );
    for v in variants {
        let base = v.id.rsplit_once('_').map(|(b, _)| b).unwrap_or_default();
        assert!(
            v.metadata
                .iter()
                .any(|(k, val)| k == "variant_of" && val == base),
            "{} does not name {base}",
            v.id
        );
        assert!(
            v.metadata.iter().any(|(k, _)| k == "description"),
            "{}",
            v.id
        );
    }
}

/// The ports of `action`'s model whose direction is not input, and every value its
/// leaves give each of them.
fn written_ports(xml: &str, action: &str) -> Vec<(String, Vec<String>)> {
    let doc = read_xml(xml).expect("the tree reads back");
    let model = doc.model(action).expect("the action's model");
    model
        .ports
        .iter()
        .filter(|p| p.direction != asmkb::bt::manifest::PortDirection::Input)
        .map(|p| {
            let mut values = Vec::new();
            for t in &doc.trees {
                t.root.walk(&mut |n| {
                    if n.id == action
                        && let Some(v) = n.attr(&p.name)
                    {
                        values.push(v.to_string());
                    }
                });
            }
            (p.name.clone(), values)
        })
        .collect()
}

#[test]
fn a_computed_pose_goes_through_the_blackboard() {
    for ex in ["paper-example.yaml", "wrs2020-belt-drive.yaml"] {
        let xml = tree(ex);
        let written = written_ports(&xml, "ComputeGrasp");
        assert_eq!(written.len(), 1, "{ex}: {written:?}");
        let (port, values) = &written[0];
        assert_eq!(port, "grasp_pose");
        assert!(!values.is_empty());
        // BT.CPP writes an output only to a blackboard entry, never a literal
        assert!(
            values
                .iter()
                .all(|v| v.starts_with('{') && v.ends_with('}')),
            "{ex}: {values:?}"
        );
        assert!(xml.contains("<inout_port name=\"grasp_pose\""));
    }
}

#[test]
fn which_poses_a_primitive_computes_is_knowledge() {
    // a user's Turtle says the alignment computes the target pose: no code changes
    let dir = tempfile::tempdir().expect("a temporary folder");
    let ttl = dir.path().join("align-computes.ttl");
    std::fs::write(
        &ttl,
        "@prefix asm: <https://w3id.org/asmkb/ontology#> .\nasm:alignToFeature asm:computesPose \"target\" .\n",
    )
    .expect("write the Turtle");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .arg("bt")
        .arg(root.join("examples/paper-example.yaml"))
        .arg("--kb")
        .arg(&ttl)
        .env("ASMKB_HOME", &root)
        .output()
        .expect("asmkb bt runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let xml = String::from_utf8(out.stdout).expect("UTF-8");
    let written = written_ports(&xml, "AlignToFeature");
    assert_eq!(
        written.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>(),
        ["target_pose"]
    );
    // and without it, the alignment only reads
    assert!(written_ports(&tree("paper-example.yaml"), "AlignToFeature").is_empty());
}
