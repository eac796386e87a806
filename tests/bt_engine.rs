//! The tick engine against BehaviorTree.CPP 4.x behavior, one test per control and
//! decorator node, after BT.CPP's own gtest cases (gtest_sequence.cpp,
//! gtest_reactive.cpp, gtest_fallback.cpp, gtest_parallel.cpp, gtest_decorator.cpp,
//! gtest_subtree.cpp).

mod bt_common;

use asmkb::bt::{Ports, Status, Tree, World, read_xml};
use bt_common::{Scripted, test_xml};

fn tree(body: &str) -> Tree {
    let doc = read_xml(&test_xml(body)).unwrap_or_else(|e| panic!("{e:?}"));
    Tree::build(&doc).unwrap_or_else(|e| panic!("{e:?}"))
}

fn main_tree(inner: &str) -> Tree {
    tree(&format!(
        "  <BehaviorTree ID=\"Main\">\n{inner}\n  </BehaviorTree>"
    ))
}

#[test]
fn sequence_remembers_the_running_child_and_restarts_after_failure() {
    // BT.CPP 4 Sequence keeps current_child_idx_ while a child is RUNNING
    let mut t = main_tree("<Sequence><C1/><A/><B/></Sequence>");
    let mut w = Scripted::default();
    w.queue
        .insert("A".into(), vec![Status::Running, Status::Running]);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(w.ticks("C1"), 1, "C1 is not re-ticked while A runs");
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!((w.ticks("A"), w.ticks("B")), (3, 1));
    // failure resets to the first child
    w.set("B", Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.ticks("C1"), 3);
}

#[test]
fn reactive_sequence_halts_the_running_child_when_an_earlier_condition_fails() {
    let mut t = main_tree("<ReactiveSequence><C1/><A/></ReactiveSequence>");
    let mut w = Scripted::default();
    w.set("A", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(w.ticks("C1"), 2, "the condition is re-checked every tick");
    assert_eq!(w.halts("A"), 0);
    w.set("C1", Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.halts("A"), 1, "the running action is halted");
    assert_eq!(w.ticks("A"), 2);
}

#[test]
fn reactive_sequence_halts_a_later_running_child_when_an_earlier_one_runs() {
    // gtest_reactive: a RUNNING child halts the others
    let mut t = main_tree("<ReactiveSequence><A key=\"1\"/><B/></ReactiveSequence>");
    let mut w = Scripted::default();
    w.set("B", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    w.set("A:1", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(w.halts("B"), 1);
}

#[test]
fn sequence_with_memory_does_not_retick_succeeded_children() {
    let mut t = main_tree("<SequenceWithMemory><A/><B/><C/></SequenceWithMemory>");
    let mut w = Scripted::default();
    w.queue
        .insert("B".into(), vec![Status::Running, Status::Failure]);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    // after RUNNING and after FAILURE, A is not ticked again
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!((w.ticks("A"), w.ticks("B"), w.ticks("C")), (1, 3, 1));
    // completed: starts over
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.ticks("A"), 2);
}

#[test]
fn fallback_stops_at_the_first_success_and_remembers_running() {
    let mut t = main_tree("<Fallback><C1/><A/><B/></Fallback>");
    let mut w = Scripted::default();
    w.set("C1", Status::Failure);
    w.queue.insert("A".into(), vec![Status::Running]);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!((w.ticks("C1"), w.ticks("A"), w.ticks("B")), (1, 2, 0));
    w.set("A", Status::Failure);
    w.set("B", Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.ticks("B"), 1);
}

#[test]
fn reactive_fallback_halts_the_running_child_when_an_earlier_condition_succeeds() {
    let mut t = main_tree("<ReactiveFallback><C1/><A/></ReactiveFallback>");
    let mut w = Scripted::default();
    w.set("C1", Status::Failure);
    w.set("A", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(w.ticks("C1"), 2);
    w.set("C1", Status::Success);
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.halts("A"), 1);
}

#[test]
fn parallel_thresholds() {
    // success_count=2 of 3: two successes win, the running one is halted
    let mut t =
        main_tree("<Parallel success_count=\"2\" failure_count=\"2\"><A/><B/><C/></Parallel>");
    let mut w = Scripted::default();
    w.set("A", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.halts("A"), 1);

    // completed children are not re-ticked
    let mut t = main_tree("<Parallel success_count=\"-1\" failure_count=\"1\"><A/><B/></Parallel>");
    let mut w = Scripted::default();
    w.queue.insert("B".into(), vec![Status::Running]);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!((w.ticks("A"), w.ticks("B")), (1, 2));

    // failure_count=2: one failure is not enough, two are
    let mut t =
        main_tree("<Parallel success_count=\"-1\" failure_count=\"2\"><A/><B/><C/></Parallel>");
    let mut w = Scripted::default();
    w.set("A", Status::Failure);
    w.set("B", Status::Running);
    w.set("C", Status::Running);
    // all must succeed: one failure makes success impossible -> FAILURE at once
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    let mut t =
        main_tree("<Parallel success_count=\"1\" failure_count=\"2\"><A/><B/><C/></Parallel>");
    let mut w = Scripted::default();
    w.set("A", Status::Failure);
    w.set("B", Status::Running);
    w.set("C", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    w.set("B", Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.ticks("A"), 1);
    assert_eq!(w.halts("C"), 1);
}

#[test]
fn parallel_rejects_thresholds_above_the_children() {
    let doc = read_xml(&test_xml(
        "<BehaviorTree ID=\"Main\"><Parallel success_count=\"3\"><A/><B/></Parallel></BehaviorTree>",
    ))
    .unwrap();
    assert!(Tree::build(&doc).is_err());
}

#[test]
fn inverter_force_success_force_failure() {
    let mut w = Scripted::default();
    w.set("C1", Status::Failure);
    assert_eq!(
        main_tree("<Inverter><C1/></Inverter>").tick_once(&mut w),
        Status::Success
    );
    assert_eq!(
        main_tree("<Inverter><A/></Inverter>").tick_once(&mut w),
        Status::Failure
    );
    assert_eq!(
        main_tree("<ForceSuccess><C1/></ForceSuccess>").tick_once(&mut w),
        Status::Success
    );
    assert_eq!(
        main_tree("<ForceFailure><A/></ForceFailure>").tick_once(&mut w),
        Status::Failure
    );
    w.set("B", Status::Running);
    assert_eq!(
        main_tree("<Inverter><B/></Inverter>").tick_once(&mut w),
        Status::Running
    );
    assert_eq!(
        main_tree("<ForceSuccess><B/></ForceSuccess>").tick_once(&mut w),
        Status::Running
    );
}

#[test]
fn retry_until_successful_ticks_a_failing_child_exactly_num_attempts_times() {
    let mut t = main_tree("<RetryUntilSuccessful num_attempts=\"3\"><A/></RetryUntilSuccessful>");
    let mut w = Scripted::default();
    w.set("A", Status::Failure);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.ticks("A"), 3, "all attempts happen within one tick");
    // succeeds on the third attempt
    let mut w = Scripted::default();
    w.queue.insert(
        "A".into(),
        vec![Status::Failure, Status::Failure, Status::Success],
    );
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.ticks("A"), 3);
    // RUNNING keeps the attempt count across ticks
    let mut w = Scripted::default();
    w.queue.insert(
        "A".into(),
        vec![
            Status::Failure,
            Status::Running,
            Status::Failure,
            Status::Failure,
        ],
    );
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    // three failed attempts; the second one was RUNNING for a tick before failing
    assert_eq!(w.ticks("A"), 4);
}

#[test]
fn retry_forever_yields_running_between_attempts() {
    let mut t = main_tree("<RetryUntilSuccessful num_attempts=\"-1\"><A/></RetryUntilSuccessful>");
    let mut w = Scripted::default();
    w.queue
        .insert("A".into(), vec![Status::Failure, Status::Failure]);
    assert_eq!(t.tick_while_running(&mut w, 10), Status::Success);
    assert_eq!(w.ticks("A"), 3);
}

#[test]
fn repeat_num_cycles() {
    let mut t = main_tree("<Repeat num_cycles=\"3\"><A/></Repeat>");
    let mut w = Scripted::default();
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.ticks("A"), 3);
    let mut w = Scripted::default();
    w.queue
        .insert("A".into(), vec![Status::Success, Status::Failure]);
    assert_eq!(t.tick_once(&mut w), Status::Failure);
    assert_eq!(w.ticks("A"), 2);
    // RUNNING in the middle: the cycle count survives the tick
    let mut w = Scripted::default();
    w.queue
        .insert("A".into(), vec![Status::Success, Status::Running]);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(w.ticks("A"), 4);
    // num_cycles=0 never ticks the child
    let mut w = Scripted::default();
    assert_eq!(
        main_tree("<Repeat num_cycles=\"0\"><A/></Repeat>").tick_once(&mut w),
        Status::Success
    );
    assert_eq!(w.ticks("A"), 0);
}

/// Echo copies `key` to the output port `out`; conditions compare `key` with `expect`.
#[derive(Default)]
struct Echo {
    seen: Vec<String>,
}

impl World for Echo {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        let k = ports.get("key").unwrap_or("-").to_string();
        self.seen.push(format!("{id}:{k}"));
        if id == "Echo" {
            ports.set("out", &format!("echo-{k}"));
        }
        Status::Success
    }
    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        self.seen
            .push(format!("{id}:{}", ports.get("key").unwrap_or("-")));
        true
    }
}

#[test]
fn subtree_remaps_ports_literals_and_autoremap() {
    let mut t = tree(
        r#"  <BehaviorTree ID="Main">
    <Sequence>
      <SubTree ID="Sub" inner="literal" result="{shared}"/>
      <A key="{shared}"/>
      <SubTree ID="Auto" _autoremap="true"/>
      <SubTree ID="Isolated"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Sequence><A key="{inner}"/><Echo key="{inner}" out="{result}"/></Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Auto">
    <B key="{shared}"/>
  </BehaviorTree>
  <BehaviorTree ID="Isolated">
    <C key="{shared}"/>
  </BehaviorTree>"#,
    );
    let mut w = Echo::default();
    assert_eq!(t.tick_once(&mut w), Status::Success);
    assert_eq!(
        w.seen,
        [
            "A:literal",
            "Echo:literal",
            "A:echo-literal",
            "B:echo-literal",
            "C:-"
        ]
    );
    assert_eq!(t.entry("shared"), Some("echo-literal"));
}

#[test]
fn halting_the_tree_halts_running_actions_and_the_trace_names_paths() {
    let mut t = main_tree("<Sequence name=\"root\"><C1/><Fallback><C2/><A/></Fallback></Sequence>");
    t.set_trace(true);
    let mut w = Scripted::default();
    w.set("C2", Status::Failure);
    w.set("A", Status::Running);
    assert_eq!(t.tick_once(&mut w), Status::Running);
    let trace = t.take_trace();
    let shown: Vec<(String, Status)> = trace.iter().map(|e| (t.path(e.node), e.status)).collect();
    assert_eq!(
        shown,
        [
            ("root/C1".to_string(), Status::Success),
            ("root/Fallback/C2".to_string(), Status::Failure),
            ("root/Fallback/A".to_string(), Status::Running),
            ("root/Fallback".to_string(), Status::Running),
            ("root".to_string(), Status::Running),
        ]
    );
    t.halt(&mut w);
    assert_eq!(w.halts("A"), 1);
    assert_eq!(t.status(t.root()), Status::Idle);
}
