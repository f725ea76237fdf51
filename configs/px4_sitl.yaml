# evade fly against PX4 SITL, two fixed-wing instances (see README "Bench test against PX4 SITL").
# PX4 instance i sends its offboard-API link to 14540 + i with MAV_SYS_ID = i + 1.
link:
  # The simulator's --origin (default: PX4 SITL's default home, PX4_HOME_LAT/LON/ALT). With
  # python -m sim_bridge --px4 PX4 takes its position from the simulator's HIL_GPS, not PX4_HOME_*.
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  f: {url: "udpin://127.0.0.1:14540", sysid: 1}
  e: {url: "udpin://127.0.0.1:14541", sysid: 2}
  speed_factor: 1.0        # PX4_SIM_SPEED_FACTOR the simulator was started with
  connect_timeout: 60.0
  phase_timeout: 600.0
