# evade fly against two Pixhawks in HITL. Real time only (speed factor 1).
# Each board's USB port (/dev/ttyACM*) belongs to the simulator (python -m sim_bridge --px4
# --serial /dev/ttyACM0, see docs/px4_sitl.md); the ground station talks to the boards' TELEM
# ports through serial adapters or radios. Serial URLs are MAVSDK's: serial://DEVICE:BAUD.
# Set MAV_SYS_ID 1 and 2 on the two boards.
link:
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  f: {url: "serial:///dev/ttyUSB0:57600", sysid: 1}
  e: {url: "serial:///dev/ttyUSB1:57600", sysid: 2}
  speed_factor: 1.0
  connect_timeout: 60.0
  command_timeout: 15.0
  phase_timeout: 900.0
