#!/usr/bin/env python3
"""Runs the trees of `asmkb serve` in BehaviorTree.CPP 4 and asks the server for repairs.

This is the integration a robot's executor copies: the robot's own code replaces the
small simulated robot (`SimRobot`) below; everything else stays.

    asmkb serve --bind 127.0.0.1:7700 &
    python3 examples/btcpp_executor.py --server http://127.0.0.1:7700 \
        --mission examples/paper-example.yaml --scenario grasp-fails-3

What it does:

1. `POST /missions` with the mission YAML; `GET /missions/{id}/tree` (BehaviorTree.CPP v4
   XML) and `GET /missions/{id}/leaves` (each leaf's `fullPath()` as BehaviorTree.CPP will
   number it, its registration ID and its port values).
2. Strips the custom leaves' port attributes (behaviortreepy registers Python leaves
   without ports, and BehaviorTree.CPP rejects an undeclared port) and the
   TreeNodesModel, registers every Action and Condition of the model as a callback, and
   loads the tree. A callback finds its ports through its node's `full_path()` in the
   leaves map; a path that is not in the map, or names another ID, is a fatal error
   (the server's path numbering disagrees with BehaviorTree.CPP's).
3. Ticks the tree. On SUCCESS the run is over. On FAILURE it posts
   `{"node": {"path", "id", "ports"}, "done": [attachments made]}` to
   `/missions/{id}/failures` for the last leaf that returned FAILURE, and applies the
   answer: `resume` ticks the root again (every step is guarded by its postcondition, so
   the steps done are skipped), `replace-tree` loads the new XML and its leaves
   (`?revision=N`), `stop` stops. It also watches the world: an attachment it finds
   made that no action of its tree made (a state deviation) stops the run at once and
   is reported the same way, with `done` listing it.

Every decision is logged as a JSON line (`--log FILE`, or stdout), the last line
`{"event": "end", "result": "success" | "stopped" | "error", "decisions": [[rung,
action], ...]}`. Exit status: 0 success, 2 stopped by the server, 1 error.

Scenarios of the simulated robot (`--scenario`):

- `nominal`: no fault.
- `grasp-fails-3`: the Grasp of one part (`--part`, by default the part grasped in the
  plan's second step) fails throughout the first three runs of the tree that reach it
  (the tree's own retry decorators included), then works.
- `out-of-order`: an attachment (`--found-done`, by default the plan's last) is found
  made before the first tick, before its turn.
- `persistent`: the Grasp of one part never works; the server's ladder climbs to a stop.

Only the standard library and behaviortreepy (`pip install behaviortreepy`).
"""

import argparse
import json
import sys
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET

import behaviortreepy as bt

SUCCESS, FAILURE = bt.NodeStatus.SUCCESS, bt.NodeStatus.FAILURE
KEEP = {"name", "ID", "_autoremap"}
MAX_RUNS = 50


class ServerError(Exception):
    pass


class Unmodelled(Exception):
    """A leaf ID the simulated robot has no model for."""


class Server:
    """The few requests of the contract (docs/SERVICE.md), over urllib."""

    def __init__(self, url):
        self.url = url.rstrip("/")

    def request(self, method, path, body=None, ctype="application/json"):
        data = body.encode("utf-8") if isinstance(body, str) else body
        req = urllib.request.Request(self.url + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", ctype)
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, r.read().decode("utf-8")
        except urllib.error.HTTPError as e:
            raise ServerError(f"{method} {path}: {e.code} {e.read().decode('utf-8', 'replace')}")
        except urllib.error.URLError as e:
            raise ServerError(f"{method} {self.url}{path}: {e.reason}")

    def json(self, method, path, body=None, ctype="application/json"):
        return json.loads(self.request(method, path, body, ctype)[1])

    def post_mission(self, yaml_text):
        return self.json("POST", "/missions", yaml_text, "application/yaml")

    def tree(self, mid, revision):
        xml = self.request("GET", f"/missions/{mid}/tree?revision={revision}")[1]
        leaves = self.json("GET", f"/missions/{mid}/leaves?revision={revision}")
        return xml, leaves

    def failure(self, mid, report):
        return self.json("POST", f"/missions/{mid}/failures", json.dumps(report))

    def delete(self, mid):
        self.request("DELETE", f"/missions/{mid}")


def attachment_ids(value):
    """`a1+a2` names two attachments made (or checked) together."""
    return [a for a in (value or "").split("+") if a]


class SimRobot:
    """A small simulated robot cell: what is detected, computed, in which hand, near or
    aligned with what, which attachments are made, which steps are verified. Actions
    succeed when their preconditions hold and change the state; conditions read it.
    Replace this class by the robot's own skills."""

    def __init__(self, grasp_faults=None, found_done=()):
        self.made = list(found_done)      # attachments made, in the order they were
        self.detected, self.pose_known = set(), set()
        self.grasp_computed = set()       # (part, arm)
        self.hand = {}                    # arm -> part
        self.held = set()                 # (arm, part) held while the other arm works
        self.moved = set()                # parts away from their station
        self.near, self.aligned = set(), set()  # (part, target)
        self.verified = set()             # steps whose postconditions were verified
        # part -> runs of the tree in which its Grasp still fails (None: always)
        self.grasp_faults = dict(grasp_faults or {})
        self.struck = set()               # parts whose Grasp failed in this run

    # -- the executor's view of time: one run of the tree after another
    def begin_run(self):
        self.struck.clear()

    def end_run(self):
        for p in self.struck:
            n = self.grasp_faults.get(p)
            if n is not None:
                self.grasp_faults[p] = n - 1

    def sense_attachments(self):
        return list(self.made)

    # -- the leaves, by registration ID; p is the leaf's port values
    def condition(self, id_, p):
        part, arm, target = p.get("part"), p.get("arm"), p.get("target")
        if id_ == "IsAttached":
            value = p.get("attachment", p.get("arg1"))
            return all(a in self.made for a in attachment_ids(value))
        if id_ == "IsDetected":
            return part in self.detected
        if id_ == "IsPoseKnown":
            return part in self.pose_known
        if id_ == "IsAtStation":
            return part not in self.moved
        if id_ in ("IsCameraAimed", "IsHomeStation", "IsMustHold"):
            return True  # the camera stays aimed; stations and holding are the KB's
        if id_ == "IsGraspComputed":
            return (part, arm) in self.grasp_computed
        if id_ == "IsGripperEmpty":
            return self.hand.get(arm) is None
        if id_ == "IsGripperClosed":
            return self.hand.get(arm) is not None
        if id_ in ("IsInHand", "VerifyGrasp"):
            return self.hand.get(arm) == part
        if id_ == "IsHolding":
            return (arm, part) in self.held and self.hand.get(arm) == part
        if id_ in ("IsNear", "VerifyPose"):
            return (part, target) in self.near
        if id_ == "IsAligned":
            return (part, target) in self.aligned
        if id_ == "IsPostconditionsVerified":
            return p.get("step") in self.verified
        raise Unmodelled(id_)

    def action(self, id_, p):
        part, arm, target = p.get("part"), p.get("arm"), p.get("target")
        if id_ == "DetectObject":
            self.detected.add(part)
            self.pose_known.add(part)
            return True
        if id_ in ("RecordDetection", "KeepLeastError"):
            return part in self.detected
        if id_ in ("MoveCamera", "ResetDriver"):
            return True
        if id_ == "ComputeGrasp":
            if part not in self.pose_known:
                return False
            self.grasp_computed.add((part, arm))
            return True
        if id_ == "OpenGripper":
            self.hand.pop(arm, None)
            self.held = {h for h in self.held if h[0] != arm}
            return True
        if id_ == "Grasp":
            if self.hand.get(arm) is not None or (part, arm) not in self.grasp_computed:
                return False
            if part in self.grasp_faults and self.grasp_faults[part] != 0:
                self.struck.add(part)
                return False
            self.hand[arm] = part
            self.moved.add(part)
            return True
        if id_ == "Hold":
            if self.hand.get(arm) != part:
                return False
            self.held.add((arm, part))
            return True
        if id_ == "Transport":
            if self.hand.get(arm) != part:
                return False
            self.near.add((part, target))
            return True
        if id_ == "AlignToFeature":
            if (part, target) not in self.near:
                return False
            self.aligned.add((part, target))
            return True
        if id_ == "Detach":
            ids = attachment_ids(p.get("attachment"))
            if not all(a in self.made for a in ids) or self.hand.get(arm) is not None:
                return False
            self.made = [a for a in self.made if a not in ids]
            self.hand[arm] = part
            self.moved.add(part)
            return True
        if id_ == "PutBack":
            if self.hand.get(arm) != part:
                return False
            del self.hand[arm]
            self.moved.discard(part)
            self.near = {n for n in self.near if n[0] != part}
            self.aligned = {n for n in self.aligned if n[0] != part}
            return True
        if id_ == "VerifyPost":
            if not all(a in self.made for a in attachment_ids(p.get("attachment"))):
                return False
            self.verified.add(p.get("step"))
            return True
        if "attachment" in p:  # a fastening skill: Screw, Press, Insert, Mount, ...
            if (part, target) not in self.aligned:
                return False
            self.made += [a for a in attachment_ids(p["attachment"]) if a not in self.made]
            return True
        raise Unmodelled(id_)


class Executor:
    def __init__(self, server, robot, log):
        self.server, self.robot, self.log = server, robot, log
        self.mid = None
        self.leaves = {}       # fullPath -> leaf of the server's map
        self.tree = None
        self.revision = None
        self.last_failed = None
        self.known = []        # attachments the executor knows made (by its tree, or reported)
        self.deviation = None  # attachments found made that nothing explains
        self.fatal = None      # a path the server's leaves map does not give
        self.unmodelled = set()
        self.decisions = []

    def emit(self, event, **kv):
        self.log.write(json.dumps({"event": event, **kv}) + "\n")
        self.log.flush()

    # -- loading a revision
    def load(self, revision):
        xml, leaves = self.server.tree(self.mid, revision)
        self.revision = leaves["revision"]
        self.leaves = {l["path"]: l for l in leaves["leaves"]}
        root = ET.fromstring(xml)
        models = root.find("TreeNodesModel")
        kinds = {}
        if models is not None:
            for m in models:
                if m.tag in ("Action", "Condition"):
                    kinds[m.get("ID")] = m.tag
            root.remove(models)
        for el in root.iter():
            if el.tag in kinds:
                for k in list(el.attrib):
                    if k not in KEEP:
                        del el.attrib[k]
        f = bt.BehaviorTreeFactory()
        for id_, kind in sorted(kinds.items()):
            cb = self.callback(id_, kind)
            if kind == "Action":
                f.register_simple_action(id_, cb)
            else:
                f.register_simple_condition(id_, cb)
        self.tree = f.create_tree_from_text(ET.tostring(root, encoding="unicode"))
        self.emit("tree", revision=self.revision, leaves=len(self.leaves))

    def callback(self, id_, kind):
        def tick(node):
            path = node.full_path()
            leaf = self.leaves.get(path)
            if leaf is None or leaf["id"] != id_:
                # an exception would cross BehaviorTree.CPP's C++; stop the run instead
                if self.fatal is None:
                    self.fatal = (
                        f"BehaviorTree.CPP ticked `{path}` ({id_}), which revision "
                        f"{self.revision}'s leaves map "
                        f"{'lacks' if leaf is None else 'gives to ' + leaf['id']}"
                    )
                return FAILURE
            if self.deviation is None:
                seen = self.robot.sense_attachments()
                new = [a for a in seen if a not in self.known]
                if new:
                    self.deviation = new
                    self.emit("deviation", found_done=new, node=path)
            if self.deviation is not None:
                ok = False  # the robot is paused: the tree unwinds to FAILURE
            else:
                ok = self.run_leaf(id_, kind, leaf["ports"])
            # the leaf reported: the last that failed, or the one that saw the deviation
            if not ok and (self.deviation is None or self.last_failed is None):
                self.last_failed = leaf
            return SUCCESS if ok else FAILURE

        return tick

    def run_leaf(self, id_, kind, ports):
        try:
            if kind == "Condition":
                return self.robot.condition(id_, ports)
            before = set(self.robot.sense_attachments())
            ok = self.robot.action(id_, ports)
            after = self.robot.sense_attachments()
            # what the tree's own actions made or undid is explained
            self.known = [a for a in self.known if a in after or a not in before]
            self.known += [a for a in after if a not in before and a not in self.known]
            return ok
        except Unmodelled:
            if id_ not in self.unmodelled:
                self.unmodelled.add(id_)
                self.emit("unmodelled-leaf", id=id_, kind=kind)
            return kind == "Action"  # unknown actions succeed, unknown conditions are false

    # -- the run
    def run(self, mission_text, prepare=None):
        """Posts the mission, loads its nominal tree, calls `prepare(self)` (to set the
        scenario's faults from the tree and plan), and runs until success or stop."""
        m = self.server.post_mission(mission_text)
        self.mid = m["id"]
        self.emit("mission", id=self.mid, name=m.get("name"))
        try:
            self.load(0)
            if prepare:
                prepare(self)
            return self.loop()
        finally:
            self.server.delete(self.mid)

    def loop(self):
        for run in range(1, MAX_RUNS + 1):
            self.last_failed, self.deviation = None, None
            self.robot.begin_run()
            status = self.tree.tick_while_running()
            self.robot.end_run()
            self.emit("run", run=run, revision=self.revision, status=str(status))
            if self.fatal:
                return self.end("error", run, why=self.fatal)
            if status == SUCCESS and self.deviation is None:
                return self.end("success", run)
            if status == SUCCESS:
                return self.end("error", run, why="the tree ticked to SUCCESS with the robot paused")
            self.tree.halt_tree()
            leaf = self.last_failed or {}
            report = {
                "node": {"path": leaf.get("path", ""), "id": leaf.get("id", ""),
                         "ports": leaf.get("ports", {})},
                "done": self.robot.sense_attachments(),
            }
            self.emit("failure", **report)
            answer = self.server.failure(self.mid, report)
            if self.deviation:
                self.known += [a for a in self.deviation if a not in self.known]
            rung, action = answer["repair"]["rung"], answer["action"]
            self.decisions.append([rung, action])
            c = answer.get("contingency") or {}
            self.emit("decision", rung=rung, action=action, repair=answer["repair"].get("name"),
                      kind=c.get("kind"), level=c.get("level"), key=c.get("key"),
                      revision=answer.get("revision"), reason=answer.get("reason"))
            if action == "stop":
                return self.end("stopped", run)
            if action == "replace-tree":
                self.load(answer["revision"])
            elif action != "resume":
                return self.end("error", run, why=f"unknown action `{action}`")
        return self.end("error", MAX_RUNS, why=f"no end after {MAX_RUNS} runs")

    def end(self, result, runs, **kv):
        self.emit("end", result=result, runs=runs, decisions=self.decisions,
                  made=self.robot.sense_attachments(), **kv)
        return {"success": 0, "stopped": 2}.get(result, 1)


def default_part(leaves):
    """The part grasped in the plan's second step (its first, if it has one step)."""
    grasps = [l["ports"] for l in leaves.values() if l["id"] == "Grasp"]
    for want in ("s1", "s0"):
        for p in grasps:
            if p.get("step") == want:
                return p["part"]
    raise ServerError("the tree has no Grasp leaf to strike")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--server", required=True, help="e.g. http://127.0.0.1:7700")
    ap.add_argument("--mission", required=True, help="the mission YAML file")
    ap.add_argument("--scenario", default="nominal",
                    choices=["nominal", "grasp-fails-3", "out-of-order", "persistent"])
    ap.add_argument("--part", help="the part whose Grasp fails (grasp-fails-3, persistent)")
    ap.add_argument("--found-done", help="the attachment found made (out-of-order)")
    ap.add_argument("--log", help="write the JSON lines here instead of stdout")
    a = ap.parse_args(argv)

    text = open(a.mission, encoding="utf-8").read()
    log = open(a.log, "w", encoding="utf-8") if a.log else sys.stdout
    robot = SimRobot()
    ex = Executor(Server(a.server), robot, log)

    def prepare(ex):
        if a.scenario in ("grasp-fails-3", "persistent"):
            part = a.part or default_part(ex.leaves)
            robot.grasp_faults[part] = 3 if a.scenario == "grasp-fails-3" else None
        if a.scenario == "out-of-order":
            found = a.found_done
            if not found:
                plan = ex.server.json("GET", f"/missions/{ex.mid}/plan?revision=0")
                found = [x for s in plan["steps"] for x in s["attachments"]][-1]
            robot.made.append(found)  # made before the first tick, by someone else
        ex.emit("scenario", scenario=a.scenario, mission=a.mission,
                grasp_faults=robot.grasp_faults, found_done=robot.sense_attachments())

    try:
        return ex.run(text, prepare)
    except ServerError as e:
        ex.emit("end", result="error", why=str(e), decisions=ex.decisions)
        return 1


if __name__ == "__main__":
    sys.exit(main())
