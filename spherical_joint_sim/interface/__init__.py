"""The ROS interface as plain data: topic names, types, frames, QoS, message contents and definitions.

No rclpy: the node and replay (:mod:`..ros`) make rclpy objects of it, the recorder writes it to MCAP."""
