//! The document model: what a BehaviorTree.CPP v4 XML file holds (trees of nodes with
//! attributes, plus the `<TreeNodesModel>` manifests), and its validator.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use smol_str::SmolStr;

use super::error::{BtError, Pos};
use super::manifest::{
    self, Builtin, ID_RULE, NodeKind, NodeManifest, PORT_RULE, is_valid_id, is_valid_port_name,
};

/// One `<root BTCPP_format="4">` document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BehaviorTreeDoc {
    /// `main_tree_to_execute`.
    pub main_tree: String,
    /// The `<BehaviorTree ID>` elements, in document order (the writer puts the main tree first).
    pub trees: Vec<TreeDef>,
    /// The custom nodes and subtree interfaces listed in `<TreeNodesModel>`.
    pub models: Vec<NodeManifest>,
}

/// One `<BehaviorTree ID="...">` with its single root node.
#[derive(Debug, Clone)]
pub struct TreeDef {
    pub id: String,
    pub root: Node,
    pub at: Option<Pos>,
}

impl PartialEq for TreeDef {
    fn eq(&self, o: &Self) -> bool {
        self.id == o.id && self.root == o.root
    }
}
impl Eq for TreeDef {}

/// One node element. `id` is the registration ID (`Sequence`, `DetectObject`, `SubTree`),
/// `attrs` its attributes in document order (ports, `name`, and for a SubTree `ID` and the
/// remappings).
#[derive(Debug, Clone, Default)]
pub struct Node {
    pub id: SmolStr,
    pub attrs: Vec<(SmolStr, SmolStr)>,
    pub children: Vec<Node>,
    /// Where the element starts, when read from a text (ignored by `==`).
    pub at: Option<Pos>,
}

impl PartialEq for Node {
    fn eq(&self, o: &Self) -> bool {
        self.id == o.id && self.attrs == o.attrs && self.children == o.children
    }
}
impl Eq for Node {}

impl std::hash::Hash for Node {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.id.hash(h);
        self.attrs.hash(h);
        self.children.hash(h);
    }
}

impl Node {
    pub fn new(id: &str) -> Node {
        Node {
            id: id.into(),
            ..Node::default()
        }
    }

    pub fn builtin(b: Builtin, children: Vec<Node>) -> Node {
        Node {
            id: b.id().into(),
            children,
            ..Node::default()
        }
    }

    /// A custom leaf (Action or Condition) with its ports.
    pub fn leaf<K: Into<SmolStr>, V: Into<SmolStr>>(
        id: &str,
        ports: impl IntoIterator<Item = (K, V)>,
    ) -> Node {
        Node {
            id: id.into(),
            attrs: ports
                .into_iter()
                .map(|(k, v)| (k.into(), v.into()))
                .collect(),
            ..Node::default()
        }
    }

    pub fn sequence(children: Vec<Node>) -> Node {
        Node::builtin(Builtin::Sequence, children)
    }
    pub fn fallback(children: Vec<Node>) -> Node {
        Node::builtin(Builtin::Fallback, children)
    }
    pub fn inverter(child: Node) -> Node {
        Node::builtin(Builtin::Inverter, vec![child])
    }
    pub fn force_success(child: Node) -> Node {
        Node::builtin(Builtin::ForceSuccess, vec![child])
    }
    pub fn force_failure(child: Node) -> Node {
        Node::builtin(Builtin::ForceFailure, vec![child])
    }
    pub fn retry(num_attempts: i64, child: Node) -> Node {
        Node::builtin(Builtin::RetryUntilSuccessful, vec![child])
            .with_attr("num_attempts", &num_attempts.to_string())
    }
    pub fn repeat(num_cycles: i64, child: Node) -> Node {
        Node::builtin(Builtin::Repeat, vec![child]).with_attr("num_cycles", &num_cycles.to_string())
    }
    pub fn parallel(success_count: i64, failure_count: i64, children: Vec<Node>) -> Node {
        Node::builtin(Builtin::Parallel, children)
            .with_attr("success_count", &success_count.to_string())
            .with_attr("failure_count", &failure_count.to_string())
    }
    /// `<SubTree ID="tree" port="value" .../>`.
    pub fn subtree<K: Into<SmolStr>, V: Into<SmolStr>>(
        tree: &str,
        remap: impl IntoIterator<Item = (K, V)>,
    ) -> Node {
        let mut n = Node::new(Builtin::SubTree.id()).with_attr("ID", tree);
        n.attrs
            .extend(remap.into_iter().map(|(k, v)| (k.into(), v.into())));
        n
    }

    pub fn with_attr(mut self, k: &str, v: &str) -> Node {
        self.attrs.push((k.into(), v.into()));
        self
    }

    /// Sets `name` (BehaviorTree.CPP's instance name), first among the attributes.
    pub fn named(mut self, name: &str) -> Node {
        self.attrs.retain(|(k, _)| k != "name");
        self.attrs.insert(0, ("name".into(), name.into()));
        self
    }

    pub fn attr(&self, k: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(a, _)| a == k)
            .map(|(_, v)| v.as_str())
    }

    pub fn name(&self) -> Option<&str> {
        self.attr("name")
    }

    /// Nodes in this subtree (this one included).
    pub fn count(&self) -> usize {
        let mut n = 0;
        self.walk(&mut |_| n += 1);
        n
    }

    /// Pre-order visit.
    pub fn walk<'a>(&'a self, f: &mut impl FnMut(&'a Node)) {
        let mut stack = vec![self];
        while let Some(n) = stack.pop() {
            f(n);
            stack.extend(n.children.iter().rev());
        }
    }

    pub fn depth(&self) -> usize {
        1 + self.children.iter().map(|c| c.depth()).max().unwrap_or(0)
    }
}

/// The attributes that are not ports on any node.
pub fn is_reserved_attr(k: &str) -> bool {
    k == "name"
}

/// `{key}` -> `Some("key")`; `{=}` is returned as `=`.
pub fn blackboard_ref(v: &str) -> Option<&str> {
    let inner = v.strip_prefix('{')?.strip_suffix('}')?;
    (!inner.is_empty() && !inner.contains(['{', '}'])).then_some(inner)
}

/// What an ID resolves to, for the validator and the builder.
#[derive(Debug, Clone, Copy)]
pub enum Resolved<'a> {
    Builtin(Builtin),
    Custom(&'a NodeManifest),
}

impl BehaviorTreeDoc {
    pub fn tree(&self, id: &str) -> Option<&TreeDef> {
        self.trees.iter().find(|t| t.id == id)
    }

    pub fn model(&self, id: &str) -> Option<&NodeManifest> {
        self.models.iter().find(|m| m.id == id)
    }

    /// The manifest a node ID stands for (built-ins first), SubTree interfaces excluded.
    pub fn resolve(&self, id: &str) -> Option<Resolved<'_>> {
        if let Some(b) = Builtin::from_id(id) {
            return Some(Resolved::Builtin(b));
        }
        self.models
            .iter()
            .find(|m| m.id == id && m.kind != NodeKind::SubTree)
            .map(Resolved::Custom)
    }

    /// Number of nodes over all trees.
    pub fn node_count(&self) -> usize {
        self.trees.iter().map(|t| t.root.count()).sum()
    }

    /// Every problem of the document, in document order: unknown IDs, ports, child counts,
    /// subtree references and recursion, names.
    pub fn validate(&self) -> Vec<BtError> {
        let mut errs = Vec::new();
        let mut seen_models = BTreeSet::new();
        for m in &self.models {
            if !is_valid_id(&m.id) {
                errs.push(BtError::InvalidName {
                    what: "node ID",
                    id: m.id.clone(),
                    rule: ID_RULE,
                    at: None,
                });
            }
            if m.kind != NodeKind::SubTree && Builtin::from_id(&m.id).is_some() {
                errs.push(BtError::Structure {
                    message: format!("<TreeNodesModel> redefines the built-in node `{}`", m.id),
                    at: None,
                });
            }
            if !seen_models.insert((m.kind == NodeKind::SubTree, m.id.clone())) {
                errs.push(BtError::Structure {
                    message: format!("<TreeNodesModel> lists `{}` twice", m.id),
                    at: None,
                });
            }
            for p in &m.ports {
                if !is_valid_port_name(&p.name) && p.name != "_autoremap" {
                    errs.push(BtError::InvalidName {
                        what: "port name",
                        id: format!("{}.{}", m.id, p.name),
                        rule: PORT_RULE,
                        at: None,
                    });
                }
            }
        }
        let mut ids = BTreeSet::new();
        for t in &self.trees {
            if !is_valid_id(&t.id) {
                errs.push(BtError::InvalidName {
                    what: "tree ID",
                    id: t.id.clone(),
                    rule: ID_RULE,
                    at: t.at,
                });
            }
            if !ids.insert(t.id.as_str()) {
                errs.push(BtError::Structure {
                    message: format!("two behavior trees have the ID `{}`", t.id),
                    at: t.at,
                });
            }
        }
        if self.tree(&self.main_tree).is_none() {
            errs.push(BtError::UnknownTree {
                id: self.main_tree.clone(),
                at: None,
            });
        }
        for t in &self.trees {
            let mut stack = vec![&t.root];
            while let Some(n) = stack.pop() {
                self.validate_node(n, &mut errs);
                stack.extend(n.children.iter().rev());
            }
        }
        if let Some(e) = self.subtree_cycle() {
            errs.push(e);
        }
        errs
    }

    fn validate_node(&self, n: &Node, errs: &mut Vec<BtError>) {
        let Some(r) = self.resolve(&n.id) else {
            let known = Builtin::ALL
                .iter()
                .map(|b| b.id())
                .chain(self.models.iter().map(|m| m.id.as_str()));
            let suggestion = known
                .map(|k| (strsim::jaro_winkler(k, &n.id), k))
                .filter(|(s, _)| *s > 0.85)
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, k)| k.to_string());
            errs.push(BtError::UnknownNode {
                id: n.id.to_string(),
                suggestion,
                at: n.at,
            });
            return;
        };
        let m = match r {
            Resolved::Builtin(b) => b.manifest(),
            Resolved::Custom(m) => m,
        };
        let (lo, hi) = m.child_bounds();
        if n.children.len() < lo || n.children.len() > hi {
            let expected = match (lo, hi) {
                (0, 0) => "no children",
                (1, 1) => "exactly one child",
                _ => "at least one child",
            };
            errs.push(BtError::ChildCount {
                node: n.id.to_string(),
                expected,
                found: n.children.len(),
                at: n.at,
            });
        }
        let mut seen = BTreeSet::new();
        for (k, _) in &n.attrs {
            if !seen.insert(k.as_str()) {
                errs.push(BtError::Structure {
                    message: format!("attribute `{k}` appears twice on `{}`", n.id),
                    at: n.at,
                });
            }
        }
        if matches!(r, Resolved::Builtin(Builtin::SubTree)) {
            self.validate_subtree(n, errs);
            return;
        }
        for (k, v) in &n.attrs {
            if is_reserved_attr(k) {
                continue;
            }
            match m.port(k) {
                None => errs.push(BtError::UnknownPort {
                    node: n.id.to_string(),
                    port: k.to_string(),
                    at: n.at,
                }),
                Some(p) => {
                    if let Some(msg) = check_value(&p.type_name, v) {
                        errs.push(BtError::BadPortValue {
                            node: n.id.to_string(),
                            port: k.to_string(),
                            message: msg,
                            at: n.at,
                        });
                    }
                }
            }
        }
        for p in &m.ports {
            if p.required() && n.attr(&p.name).is_none() {
                errs.push(BtError::MissingPort {
                    node: n.id.to_string(),
                    port: p.name.clone(),
                    at: n.at,
                });
            }
        }
    }

    fn validate_subtree(&self, n: &Node, errs: &mut Vec<BtError>) {
        let Some(id) = n.attr("ID") else {
            errs.push(BtError::MissingPort {
                node: n.id.to_string(),
                port: "ID".into(),
                at: n.at,
            });
            return;
        };
        if self.tree(id).is_none() {
            errs.push(BtError::UnknownTree {
                id: id.to_string(),
                at: n.at,
            });
        }
        if let Some(v) = n.attr("_autoremap")
            && v != "true"
            && v != "false"
        {
            errs.push(BtError::BadPortValue {
                node: format!("SubTree {id}"),
                port: "_autoremap".into(),
                message: format!("expected `true` or `false`, found `{v}`"),
                at: n.at,
            });
        }
        let iface = self
            .models
            .iter()
            .find(|m| m.kind == NodeKind::SubTree && m.id == id);
        for (k, _) in &n.attrs {
            if k == "ID" || k == "_autoremap" || is_reserved_attr(k) {
                continue;
            }
            if !is_valid_port_name(k) {
                errs.push(BtError::InvalidName {
                    what: "port name",
                    id: k.to_string(),
                    rule: PORT_RULE,
                    at: n.at,
                });
            } else if let Some(m) = iface
                && m.port(k).is_none()
            {
                errs.push(BtError::UnknownPort {
                    node: format!("SubTree {id}"),
                    port: k.to_string(),
                    at: n.at,
                });
            }
        }
        let autoremap = n.attr("_autoremap") == Some("true");
        if let Some(m) = iface
            && !autoremap
        {
            for p in &m.ports {
                if p.required() && n.attr(&p.name).is_none() {
                    errs.push(BtError::MissingPort {
                        node: format!("SubTree {id}"),
                        port: p.name.clone(),
                        at: n.at,
                    });
                }
            }
        }
    }

    /// A SubTree that (indirectly) instantiates itself.
    fn subtree_cycle(&self) -> Option<BtError> {
        let mut edges: BTreeMap<&str, Vec<(&str, Option<Pos>)>> = BTreeMap::new();
        for t in &self.trees {
            let e = edges.entry(t.id.as_str()).or_default();
            t.root.walk(&mut |n| {
                if n.id == "SubTree"
                    && let Some(id) = n.attr("ID")
                {
                    e.push((id, n.at));
                }
            });
        }
        // iterative DFS with colors
        let mut color: HashMap<&str, u8> = HashMap::new();
        for start in edges.keys().copied() {
            if color.get(start).copied().unwrap_or(0) != 0 {
                continue;
            }
            let mut stack: Vec<(&str, usize)> = vec![(start, 0)];
            color.insert(start, 1);
            while let Some((v, i)) = stack.pop() {
                let succ = edges.get(v).map(|s| s.as_slice()).unwrap_or(&[]);
                if i < succ.len() {
                    stack.push((v, i + 1));
                    let (w, at) = succ[i];
                    match color.get(w).copied().unwrap_or(0) {
                        0 => {
                            color.insert(w, 1);
                            stack.push((w, 0));
                        }
                        1 => {
                            return Some(BtError::Structure {
                                message: format!(
                                    "behavior tree `{w}` instantiates itself through SubTree nodes (from `{v}`)"
                                ),
                                at,
                            });
                        }
                        _ => {}
                    }
                } else {
                    color.insert(v, 2);
                }
            }
        }
        None
    }
}

/// Checks a literal value against a port type; blackboard references always pass.
fn check_value(type_name: &str, v: &str) -> Option<String> {
    if blackboard_ref(v).is_some() {
        return None;
    }
    match type_name {
        manifest::types::INT => v
            .trim()
            .parse::<i64>()
            .err()
            .map(|_| format!("expected an integer, found `{v}`")),
        manifest::types::BOOL => (v != "true" && v != "false")
            .then(|| format!("expected `true` or `false`, found `{v}`")),
        manifest::types::POSE => super::pose::parse_pose(v).err(),
        _ => None,
    }
}
