# Parameters of the `record` node (demo_recorder.record_node.RecordConfig).
# Use: record --out BAG --ros-args --params-file <share>/demo_recorder/config/record.yaml
# `output` has no default on purpose: every recording names a new bag directory.
recorder:
  ros__parameters:
    # topics: default the pose and the markers topics of drone_sim.interfaces, relative
    # (under the node's namespace); to record others: topics: ['drone/pose', 'drone/odom']
    flush_period: 0.5      # s between crash-safe flushes (at most this much lost on SIGKILL)
    qos_depth: 1000        # subscription queue depth (1 s of poses at 1 kHz)
    duration: 0.0          # s from the first subscription; 0 = until Ctrl-C / SIGTERM
