"""What the bridge and vehicle sides share, one concern per module and no ROS import: the scenario's schema and its
loading, the registry of choices, the scenario's limits, physical constants, input files, traffic kinematics, LTI
propagation, convergence, sensor noise, topic conventions, the nodes' parameter table, errors and result files."""
