"""The ROS 2 side: the node, replay and the rclpy helpers. The only package that imports rclpy."""
