"""The real-time loop of `gpibot run`: the session around the robot (or the simulated
bench), one frame through the host, camera capture, safety rules, metrics and the status line."""
