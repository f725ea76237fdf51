# evade fly against two Pixhawks in HITL (USB serial). Real time only (speed factor 1).
# Serial URLs are MAVSDK's: serial://DEVICE:BAUD. Set MAV_SYS_ID 1 and 2 on the two boards.
link:
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  f: {url: "serial:///dev/ttyACM0:921600", sysid: 1}
  e: {url: "serial:///dev/ttyACM1:921600", sysid: 2}
  speed_factor: 1.0
  connect_timeout: 60.0
  command_timeout: 15.0
  phase_timeout: 900.0
