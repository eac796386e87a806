<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="s">
      <SubTree ID="Pick" part="pA" arm="{arm}"/>
      <Fallback>
        <IsAttached attachment="a0"/>
        <RetryUntilSuccessful num_attempts="3">
          <Screw part="pB" target="pC"/>
        </RetryUntilSuccessful>
      </Fallback>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Pick">
    <ReactiveSequence>
      <Inverter><AlwaysFailure/></Inverter>
      <Screw part="{part}" target="x"/>
    </ReactiveSequence>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="Screw">
      <input_port name="part" type="std::string">the part</input_port>
      <input_port name="target"/>
      <MetadataFields><Metadata key="k" value="v"/></MetadataFields>
    </Action>
    <Condition ID="IsAttached">
      <input_port name="attachment" type="std::string"/>
    </Condition>
    <SubTree ID="Pick">
      <input_port name="part"/>
      <inout_port name="arm"/>
    </SubTree>
  </TreeNodesModel>
</root>
