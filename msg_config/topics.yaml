# Topic names, message types and QoS of the node suite: every node and the recorder read this file.
# QoS fields as rosbag2 writes them (history, depth, reliability, durability, deadline, lifespan, liveliness,
# liveliness_lease_duration, avoid_ros_namespace_conventions); durations in seconds, 0 = infinite.
qos_profiles:
  lockstep:            # nothing may be dropped between the two halves of Figure 4
    history: keep_all
    depth: 0
    reliability: reliable
    durability: volatile
  status:              # handshake and run state: late joiners get the latest
    history: keep_last
    depth: 20
    reliability: reliable
    durability: transient_local
  stream:              # virtual sensors, vehicle streams, /clock: every committed sample delivered
    history: keep_all
    depth: 0
    reliability: reliable
    durability: volatile

lockstep:              # docs/protocol.md; {vehicle} is the vehicle's name in the scenario
  status:     {topic: /vbi/lockstep/status,               type: std_msgs/msg/String,       qos: status}
  deflection: {topic: "/vbi/lockstep/{vehicle}/deflection", type: sensor_msgs/msg/JointState, qos: lockstep}
  loads:      {topic: "/vbi/lockstep/{vehicle}/loads",      type: sensor_msgs/msg/JointState, qos: lockstep}
  road:       {topic: "/vbi/lockstep/{vehicle}/road",       type: sensor_msgs/msg/JointState, qos: status}

clock: {topic: /clock, type: rosgraph_msgs/msg/Clock, qos: stream}

sensors:               # one topic per point and quantity; {point} is the sensor point id
  displacement: {topic: "/bridge/sensors/p{point}/displacement", type: geometry_msgs/msg/Vector3Stamped, qos: stream}
  velocity:     {topic: "/bridge/sensors/p{point}/velocity",     type: geometry_msgs/msg/TwistStamped,    qos: stream}
  acceleration: {topic: "/bridge/sensors/p{point}/acceleration", type: sensor_msgs/msg/Imu,               qos: stream}

vehicle:               # each vehicle's own streams (drive-by monitoring); {vehicle} is its name in the scenario
  body:        {topic: "/vehicle/{vehicle}/body/imu",       type: sensor_msgs/msg/Imu,        qos: stream}
  front_axle:  {topic: "/vehicle/{vehicle}/front_axle/imu", type: sensor_msgs/msg/Imu,        qos: stream}
  rear_axle:   {topic: "/vehicle/{vehicle}/rear_axle/imu",  type: sensor_msgs/msg/Imu,        qos: stream}
  dofs:        {topic: "/vehicle/{vehicle}/dofs",           type: sensor_msgs/msg/JointState, qos: stream}
  tyre_loads:  {topic: "/vehicle/{vehicle}/tyre_loads",     type: sensor_msgs/msg/JointState, qos: stream}
