"""The onboard companion application: camera, navigation policy, flight control through MAVSDK."""
