"""The ground every part of the stack stands on: no part here imports another of our packages.

    ros_interface    topics, QoS, message helpers, the nodes' main()
    controller_node  the one thin node every controller runs in
    lockstep         the lockstep protocol without ROS (simulator side, answerer side) and the pressure limit
    contract         the controller contract (a typing.Protocol)
    memory           allocator settings for long-lived nodes
    bag              MCAP bags as rosbag2 writes them: types, QoS, writer, repair
    sample_bag       training samples written as a bag
    run_spec         a run described in YAML: nodes, parameters, remappings
    launcher         starts a run's nodes, one process each (runs, training simulators)
    paths            where the installed configs are; the environment child processes need
"""
