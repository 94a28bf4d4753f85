# diagnostic_aggregator analyzers for the rig: the plant's and the controller's /diagnostics
# statuses ("/hydraulic_plant: rig", "/backstepping_controller: control loop") grouped under
# "Hydraulic rig", each reported STALE when it has not come for its timeout.
#
#   ros2 run diagnostic_aggregator aggregator_node --ros-args \
#     --params-file config/diagnostic_aggregator.yaml
#   ros2 run rqt_robot_monitor rqt_robot_monitor    # or Foxglove's Diagnostics panel
#
# The analyzers match on the node's name inside the status name ("contains"), so a rig under a
# namespace ("/rig1/hydraulic_plant: rig") is grouped the same way; "expected" lists the names
# of a rig in the root namespace, which the aggregator shows STALE until they arrive.
analyzers:
  ros__parameters:
    path: Aggregation
    hydraulic_rig:
      type: diagnostic_aggregator/AnalyzerGroup
      path: Hydraulic rig
      analyzers:
        plant:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Plant
          contains: ['hydraulic_plant: ']
          expected: ['/hydraulic_plant: rig']
          timeout: 1.0  # [s] the plant publishes at diagnostics_rate, 10 Hz by default
        controller:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Controller
          contains: ['backstepping_controller: ']
          expected: ['/backstepping_controller: control loop']
          timeout: 1.0  # [s] the controller publishes at 5 Hz
