"""Thin rclpy nodes: message -> numpy -> core -> message. One module per executable."""
