"""Loads trees written by `asmkb bt` into BehaviorTree.CPP 4 (its Python bindings,
behaviortreepy) and ticks them once to SUCCESS with every condition true.

behaviortreepy registers Python leaves without ports, and BehaviorTree.CPP rejects a
port attribute its node does not declare; so the custom leaves' port attributes are
removed first (their ports are checked by asmkb's own validator against the
TreeNodesModel). Everything else is BehaviorTree.CPP's to check: the root format, the
TreeNodesModel, every built-in node and its attributes (RetryUntilSuccessful
num_attempts, Repeat num_cycles, SubTree IDs and remappings), the tree structure.

Usage: python3 tests/btcpp/load_check.py TREE.xml [...]; exit 1 on any failure.
"""

import sys
import xml.etree.ElementTree as ET

import behaviortreepy as bt

BUILTIN = {
    "Sequence", "ReactiveSequence", "SequenceWithMemory", "Fallback", "ReactiveFallback",
    "Parallel", "ParallelAll", "IfThenElse", "WhileDoElse", "Switch2", "Switch3", "Switch4",
    "Switch5", "Switch6", "Inverter", "ForceSuccess", "ForceFailure", "RetryUntilSuccessful",
    "Repeat", "KeepRunningUntilFailure", "Delay", "Timeout", "RunOnce", "Precondition",
    "SubTree", "AlwaysSuccess", "AlwaysFailure", "SetBlackboard", "Sleep", "Script",
    "ScriptCondition", "UnsetBlackboard", "WasEntryUpdated", "SkipUnlessUpdated",
    "WaitValueUpdate", "LoopInt", "LoopDouble", "LoopString", "LoopBool",
}
KEEP = {"name", "ID", "_autoremap"}


def check(path):
    tree = ET.parse(path)
    root = tree.getroot()
    models = root.find("TreeNodesModel")
    actions, conditions = set(), set()
    if models is not None:
        for m in models:
            if m.tag == "Action":
                actions.add(m.get("ID"))
            elif m.tag == "Condition":
                conditions.add(m.get("ID"))
        root.remove(models)
    for bt_def in root.findall("BehaviorTree"):
        for el in bt_def.iter():
            if el.tag in actions or el.tag in conditions:
                for k in list(el.attrib):
                    if k not in KEEP:
                        del el.attrib[k]
            elif el.tag not in BUILTIN and el.tag != "BehaviorTree":
                raise SystemExit(f"{path}: <{el.tag}> is neither built in nor in the TreeNodesModel")
    f = bt.BehaviorTreeFactory()
    for a in sorted(actions):
        f.register_simple_action(a, lambda node: bt.NodeStatus.SUCCESS)
    for c in sorted(conditions):
        # every condition true: the tree must tick through to SUCCESS (the loading is
        # the check; asmkb's own engine runs the semantics against a simulated world)
        f.register_simple_condition(c, lambda node: bt.NodeStatus.SUCCESS)
    text = ET.tostring(root, encoding="unicode")
    t = f.create_tree_from_text(text)
    status = t.tick_while_running()
    if status != bt.NodeStatus.SUCCESS:
        raise SystemExit(f"{path}: BehaviorTree.CPP ticked it to {status}")
    print(f"{path}: loaded by BehaviorTree.CPP 4 ({len(actions)} actions, {len(conditions)} conditions), ticked to SUCCESS")


def self_test(path):
    """The check can fail: a misspelt built-in attribute must be rejected."""
    import tempfile

    text = open(path, encoding="utf-8").read()
    if "num_attempts=" not in text:
        raise SystemExit(f"{path}: no RetryUntilSuccessful to corrupt for the self-test")
    with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as f:
        f.write(text.replace("num_attempts=", "num_attemptz=", 1))
    try:
        check(f.name)
    except RuntimeError as e:
        print(f"self-test: BehaviorTree.CPP rejected a corrupted tree as it should ({e})")
        return
    raise SystemExit("self-test: a tree with a misspelt built-in port was accepted")


if __name__ == "__main__":
    args = sys.argv[1:]
    if args and args[0] == "--self-test":
        self_test(args[1])
        args = args[2:]
    for p in args:
        check(p)
