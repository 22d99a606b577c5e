"""rclpy nodes around pcr_core: inverse (target -> nine tensions), simulator (tensions -> pose),
trajectory (setpoints + tracking error), and a one-process bringup. See msgs_doc/ for the contract."""
