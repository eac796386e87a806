//! How BehaviorTree.CPP 4 names the nodes of a tree it builds from our XML, so that a
//! failure an executor reports by `TreeNode::fullPath()` maps back to its node.
//!
//! BT.CPP numbers nodes (`UID`) from 1 in creation order: depth first, a SubTree's body
//! right after its SubTree node. A node's path is the path of the SubTrees that hold it
//! (each `name` if the SubTree element has one, else `TreeID::UID`), `/`-separated,
//! then the node's own component: its `name`, or `ID::UID` when the name is its
//! registration ID (no name given, or the same). This was read off behaviortreepy
//! (BT.CPP 4's bindings); `examples/btcpp_executor.py` checks every leaf it ticks
//! against [`leaves`].

use std::collections::HashMap;

use super::manifest::NodeKind;
use super::model::{BehaviorTreeDoc, Node, blackboard_ref, is_reserved_attr};

/// One leaf (action or condition) as BT.CPP instantiates it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Leaf {
    /// `TreeNode::fullPath()`.
    pub path: String,
    /// `TreeNode::UID()`.
    pub uid: u32,
    /// The registration ID (`DetectObject`).
    pub id: String,
    pub kind: NodeKind,
    /// Its ports with blackboard references resolved through the SubTree remappings
    /// (a value that stays `{key}` was not given by any enclosing SubTree).
    pub ports: Vec<(String, String)>,
    /// The IDs of the SubTrees that hold it, outermost first.
    pub subtrees: Vec<String>,
    /// The `name` of the closest enclosing node that has one in the main tree (the
    /// mission step's label, `place pC on pD`), if any.
    pub step_label: Option<String>,
}

/// Every leaf of `doc`'s main tree, in BT.CPP's creation order (SubTrees expanded).
pub fn leaves(doc: &BehaviorTreeDoc) -> Vec<Leaf> {
    let mut out = Vec::new();
    let Some(main) = doc.tree(&doc.main_tree) else {
        return out;
    };
    let mut w = Walker {
        doc,
        uid: 0,
        out: &mut out,
    };
    let scope = HashMap::new();
    w.node(&main.root, "", &scope, &mut Vec::new(), None, 0);
    out
}

struct Walker<'a, 'o> {
    doc: &'a BehaviorTreeDoc,
    uid: u32,
    out: &'o mut Vec<Leaf>,
}

/// Deeper than this, the document recurses (the validator refuses it); stop.
const MAX_SUBTREE_DEPTH: usize = 64;

impl Walker<'_, '_> {
    fn node(
        &mut self,
        n: &Node,
        prefix: &str,
        scope: &HashMap<String, String>,
        subtrees: &mut Vec<String>,
        label: Option<&str>,
        depth: usize,
    ) {
        self.uid += 1;
        let uid = self.uid;
        if n.id == "SubTree" {
            let Some(target) = n.attr("ID") else { return };
            let Some(def) = self.doc.tree(target) else {
                return;
            };
            if depth >= MAX_SUBTREE_DEPTH {
                return;
            }
            let component = match n.name() {
                Some(name) => name.to_string(),
                None => format!("{target}::{uid}"),
            };
            let mut inner: HashMap<String, String> = if n.attr("_autoremap") == Some("true") {
                scope.clone()
            } else {
                HashMap::new()
            };
            for (k, v) in &n.attrs {
                if k == "ID" || k == "_autoremap" || is_reserved_attr(k) {
                    continue;
                }
                let value = match blackboard_ref(v) {
                    Some(key) => scope.get(key).cloned().unwrap_or_else(|| v.to_string()),
                    None => v.to_string(),
                };
                inner.insert(k.to_string(), value);
            }
            subtrees.push(target.to_string());
            let path = format!("{prefix}{component}/");
            self.node(&def.root, &path, &inner, subtrees, label, depth + 1);
            subtrees.pop();
            return;
        }
        let kind = self.doc.model(&n.id).map(|m| m.kind);
        match kind {
            Some(kind @ (NodeKind::Action | NodeKind::Condition)) => {
                let name = n.name().unwrap_or(&n.id);
                let component = if name == n.id {
                    format!("{name}::{uid}")
                } else {
                    name.to_string()
                };
                let ports = n
                    .attrs
                    .iter()
                    .filter(|(k, _)| !is_reserved_attr(k))
                    .map(|(k, v)| {
                        let value = match blackboard_ref(v) {
                            Some(key) => scope.get(key).cloned().unwrap_or_else(|| v.to_string()),
                            None => v.to_string(),
                        };
                        (k.to_string(), value)
                    })
                    .collect();
                self.out.push(Leaf {
                    path: format!("{prefix}{component}"),
                    uid,
                    id: n.id.to_string(),
                    kind,
                    ports,
                    subtrees: subtrees.clone(),
                    step_label: label.map(str::to_string),
                });
            }
            _ => {
                // a control or decorator: in the main tree, a named one labels a step
                let label = if subtrees.is_empty() {
                    n.name().or(label)
                } else {
                    label
                };
                for c in &n.children {
                    self.node(c, prefix, scope, subtrees, label, depth);
                }
            }
        }
    }
}

/// The leaf `path` names, or (when `path` is empty or names none) the first leaf whose
/// ID is `id` and whose ports include every `(port, value)` of `ports`, among the leaves
/// `eligible` accepts (e.g. those of steps not done).
pub fn find<'l>(
    leaves: &'l [Leaf],
    path: &str,
    id: &str,
    ports: &[(String, String)],
    eligible: impl Fn(&Leaf) -> bool,
) -> Option<&'l Leaf> {
    if !path.is_empty()
        && let Some(l) = leaves.iter().find(|l| l.path == path)
    {
        return Some(l);
    }
    leaves.iter().filter(|l| eligible(l)).find(|l| {
        l.id == id
            && ports
                .iter()
                .all(|(k, v)| l.ports.iter().any(|(pk, pv)| pk == k && pv == v))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bt::xml::read_xml;

    // The numbering behaviortreepy (BT.CPP 4.x) gives this document, read off its
    // `full_path()` and `uid()` when the leaves were ticked.
    const DOC: &str = r#"<root BTCPP_format="4" main_tree_to_execute="Main">
<BehaviorTree ID="Main"><Sequence name="seq"><A name="A"/><SubTree ID="Sub" name="Sub" p="1"/><A name="x"/><SubTree ID="Sub" p="2"/></Sequence></BehaviorTree>
<BehaviorTree ID="Sub"><Sequence><A/><Inverter><B q="{p}"/></Inverter><ForceSuccess><B name="bee" q="3"/></ForceSuccess></Sequence></BehaviorTree>
<TreeNodesModel><Action ID="A"/><Action ID="B"><input_port name="q"/></Action>
<SubTree ID="Sub"><input_port name="p"/></SubTree></TreeNodesModel>
</root>"#;

    #[test]
    fn paths_and_uids_follow_btcpp() {
        let doc = read_xml(DOC).expect("the document reads");
        let got: Vec<(String, u32)> = leaves(&doc).into_iter().map(|l| (l.path, l.uid)).collect();
        let want = [
            ("A::2", 2),
            ("Sub/A::5", 5),
            ("Sub/B::7", 7),
            ("Sub/bee", 9),
            ("x", 10),
            ("Sub::11/A::13", 13),
            ("Sub::11/B::15", 15),
            ("Sub::11/bee", 17),
        ];
        let want: Vec<(String, u32)> = want.iter().map(|(p, u)| (p.to_string(), *u)).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn ports_resolve_through_the_remapping_and_find_falls_back_to_id_and_ports() {
        let doc = read_xml(DOC).expect("the document reads");
        let all = leaves(&doc);
        let qs: Vec<&str> = all
            .iter()
            .filter(|l| l.id == "B" && !l.path.ends_with("bee"))
            .filter_map(|l| l.ports.first().map(|(_, v)| v.as_str()))
            .collect();
        assert_eq!(qs, ["1", "2"]);
        let q2 = [("q".to_string(), "2".to_string())];
        let by_ports = find(&all, "", "B", &q2, |_| true).expect("found by ports");
        assert_eq!(by_ports.path, "Sub::11/B::15");
        let by_path = find(&all, "Sub/bee", "ignored", &[], |_| true).expect("found by path");
        assert_eq!(by_path.uid, 9);
        assert!(find(&all, "no/such::1", "C", &[], |_| true).is_none());
    }
}
