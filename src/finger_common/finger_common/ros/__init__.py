"""The ROS layer that the nodes share: topic names and QoS (topics), message <-> plain numbers
(messages), starting, spinning and stopping a node (spinning), the run key's parameter and
signatures (run_key). Everything that imports rclpy lives here or in a node; the rest of
finger_common (bags, the launcher, settings, auth) stays free of ROS."""
