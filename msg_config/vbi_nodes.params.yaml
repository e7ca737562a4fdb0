# ROS parameters of the node suite (ros2 run vbi <node> --ros-args --params-file this-file).
# A relative scenario path is looked up in msg_config/ when it does not exist from the working directory.
bridge_node:
  ros__parameters:
    scenario: paper_three_span.yaml
    bridge_model: plate
    real_time_factor: 0.0            # 0: as fast as possible; 1: paced to the wall clock
    step_timeout_s: 10.0
    startup_timeout_s: 60.0
    wait_for_subscribers: -1         # -1: wait for a running recorder's subscriptions (none: start at once); N: N each
    low_latency: true                # hold a 0 us CPU wake-up latency request (/dev/cpu_dma_latency) while running
    accelerometer_includes_gravity: true
    summary_path: ""
    run_id: ""                       # accept only this run (empty: the first vehicle that says hello)

vehicle_node:
  ros__parameters:
    scenario: paper_three_span.yaml
    speed_m_s: 20.0
    road: scenario                   # scenario | smooth | rough
    seed: -1                         # -1: the scenario's road seed
    window_steps: -1                 # -1: the scenario's; 0: whole crossing; 1: step by step
    parts: 2                         # each long window's iterations go to the bridge in this many parts (1: one)
    min_part_steps: 500              # ... none shorter than this
    low_latency: true                # hold a 0 us CPU wake-up latency request (/dev/cpu_dma_latency) while running
    run_id: ""
    step_timeout_s: 10.0
    startup_timeout_s: 60.0
    integration_method: exact
    vehicle_damping_scale: 1.0
    real_time_factor: 0.0
    wait_for_subscribers: -1         # as the bridge's
    summary_path: ""

recorder_node:
  ros__parameters:
    scenario: paper_three_span.yaml
    output: bags/run.mcap
    topics: [""]                     # empty: every committed stream (sensors, vehicle, /clock)
    chunk_size_bytes: 262144
    finish_timeout_s: 10.0
    idle_timeout_s: 0.0
    summary_path: ""

replay_node:
  ros__parameters:
    input: bags/paper_three_span_20ms.mcap
    rate: 1.0                        # 0: as fast as possible
    topics: [""]
    wait_for_subscribers: 0
    startup_timeout_s: 30.0
