"""PyBullet software-in-the-loop bridge: world, vehicle, camera and a PX4-like MAVLink autopilot."""
