"""rclpy node shells of pam_control: I/O, parameters and timing around the pure core."""
