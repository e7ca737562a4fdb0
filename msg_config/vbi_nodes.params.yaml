# ROS parameters of the node suite (ros2 run vbi <node> --ros-args --params-file this-file).
# A relative scenario path is looked up in msg_config/ when it does not exist from the working directory.
bridge_node:
  ros__parameters:
    scenario: paper_three_span.yaml
    bridge_model: plate
    window_steps: -1                 # -1: the scenario's; 0: whole crossing; 1: step by step
    window_parts: 2                  # parts each window is exchanged in (the halves overlap); 1: whole windows
    real_time_factor: 0.0            # 0: as fast as possible; 1: paced to the wall clock
    step_timeout_s: 10.0
    startup_timeout_s: 60.0
    wait_for_subscribers: -1         # -1: wait for a running recorder's subscriptions (none: start at once); N: N each
    low_latency: true                # hold a 0 us CPU wake-up latency request (/dev/cpu_dma_latency) while running
    cpu: -1                          # run on this CPU only (-1: the OS decides; vbi run gives each node its own if it can)
    accelerometer_includes_gravity: true
    summary_path: ""
    run_id: ""                       # the run's identifier, adopted by the vehicle nodes (empty: a random one)

vehicle_node:
  ros__parameters:
    scenario: paper_three_span.yaml
    vehicle: ""                      # the scenario's vehicle to run (empty: its only one); one node per vehicle
    speed_m_s: 20.0                  # a scenario with one vehicle (traffic gives its own speeds)
    road: scenario                   # scenario | smooth | rough (every vehicle node of a run: the same)
    seed: -1                         # -1: the scenario's road seed
    low_latency: true                # hold a 0 us CPU wake-up latency request (/dev/cpu_dma_latency) while running
    cpu: -1                          # as the bridge's
    run_id: ""                       # join only this run (empty: the bridge's)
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
    overwrite: false                 # true: a finished run replaces an existing log at output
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
