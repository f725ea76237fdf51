# evade fly against two emulated PX4s (python -m sim_bridge --vehicles 2, or evade fly --start-sim).
# Ports as PX4 SITL multi-vehicle: instance i sends its offboard-API link to 14540 + i.
# Everything else (scenario, guidance, tiles, Sarsa) is configs/default.yaml's.
link:
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}   # PX4 SITL's default home
  f: {url: "udpin://127.0.0.1:14540", sysid: 1}
  e: {url: "udpin://127.0.0.1:14541", sysid: 2}
  speed_factor: 25.0       # K the emulator runs at with --start-sim (PX4 CI uses 10)
  setpoint_rate: 5.0       # Hz of autopilot time (PX4 needs > 2 Hz)
  telemetry_rate: 10.0     # Hz of autopilot time: ATTITUDE (the clock), GLOBAL_POSITION_INT
  offboard_warmup: 1.5     # s of setpoints before OFFBOARD (PX4: > 2 Hz for > 1 s)
  entry: matched           # episodes start at the entry and lead agent.mdp.sample_entry draws
  entry_delay_max: 10.0    # (entry: loiter) the two UAVs leave their loiters up to 10 s apart
  phase_timeout: 400.0     # s of autopilot time per phase before an abort
  link_timeout: 3.0        # wall s of silence = link lost (MAVSDK's heartbeat timeout)
  # Offboard loss is judged in autopilot time, as PX4 SITL in lockstep does: PX4's default
  # COM_OF_LOSS_T = 1 s is 0.04 s of wall time at K = 25, tighter than a Python ground station
  # on a loaded 2-core machine can promise. Emulated runs allow 10 s of autopilot time
  # (0.4 s wall at K = 25); `evade preflight` shows the value a real vehicle has.
  sim_params: {COM_OF_LOSS_T: 10.0}
  # Faults between ground station and vehicles (harness/flight/fault_proxy.py; wall-clock seconds; or
  # `evade fly --faults loss=0.2,jitter=30ms`). Off unless a value is set, e.g.:
  # faults:
  #   up:   {loss: 0.05}
  #   down: {loss: 0.05, jitter: 0.01, reorder: 0.05, cut: 2.0, cut_at: 20.0, cut_every: 40.0}
  #   seed: 7               # default: the run's seed
  # max_picture_age: 0.25   # autopilot s (groundstation/freshness.py)
