<?xml version="1.0"?>
<!--
  PX4-like fixed-wing attitude and rate control as JSBSim FCS components (C++ speed).

  The same loops, gains, limits and order of operations as the Python
  sim_bridge.autopilot.FwAttitudeController (whose docstring names the PX4 sources it emulates),
  so that one fdm.run() also runs the autopilot. sim_bridge/dynamics.py selects it with
  JSBSimVehicle(inner_loops="jsbsim") and writes every ap/param/* property from
  FwAttitudeParams at reset; the values below are the FwAttitudeParams defaults
  (tests/test_autopilot.py checks that they agree).

  Inputs (set by sim_bridge/dynamics.py before each block of fdm.run() calls):
    fcs/roll-sp-rad     roll setpoint, rad, + right wing down
    fcs/pitch-sp-rad    pitch setpoint, rad, + nose up
    fcs/throttle-sp     thrust setpoint, 0..1
    ap/engaged          1: this channel drives the surfaces and throttle;
                        0: it does not run at all (channel execute="ap/engaged"), and whatever
                        writes fcs/*-cmd-norm (the Python controller, run_actuators) flies.
  Outputs (JSBSim conventions, read by the servo channel of aerosonde_mini.xml in the same
  frame): fcs/aileron-cmd-norm, fcs/elevator-cmd-norm (+ nose down), fcs/rudder-cmd-norm,
  fcs/throttle-pos-norm (written directly: FGFCS copies throttle-cmd-norm to -pos-norm before
  the channels run, so writing -cmd-norm here would act one frame late).

  Timing: JSBSim runs Propagate, then this system, then the servos and the aerodynamics in
  every frame, so the loops see the state of this frame (the Python controller, which runs
  between fdm.run() calls, acts one frame later). Airspeed (velocities/vt-fps) comes from
  FGAuxiliary, which runs after the systems: it is one frame old, as in the Python path.

  Parameters: ap/param/* hold the PX4 values; the channel "parameters" turns them into the
  constants ap/k/* (radians, reciprocals, slopes) and runs only while ap/params-changed is 1
  (set it after writing any ap/param/*; the channel clears it), so the per-frame channel reads
  one property per constant.

  Rate-loop integrators: an fcs_function that reads its own output (the previous frame's value),
  as PX4's rate controller does; anti-windup freezes the integration in the direction that
  would deepen a saturation of the previous frame's unclamped output (ap/*-rate-out).
-->
<system name="PX4-like fw_att_control">

  <property value="0"> ap/engaged </property>
  <property value="1"> ap/params-changed </property>
  <property value="0"> fcs/roll-sp-rad </property>
  <property value="0"> fcs/pitch-sp-rad </property>
  <property value="0"> fcs/throttle-sp </property>

  <!-- PX4 parameters (PX4 names and units: deg, deg/s, s, m/s, normalised). -->
  <property value="0.3"> ap/param/FW_R_TC </property>
  <property value="0.4"> ap/param/FW_P_TC </property>
  <property value="70.0"> ap/param/FW_R_RMAX </property>
  <property value="60.0"> ap/param/FW_P_RMAX_POS </property>
  <property value="60.0"> ap/param/FW_P_RMAX_NEG </property>
  <property value="50.0"> ap/param/FW_Y_RMAX </property>
  <property value="50.0"> ap/param/FW_R_LIM </property>
  <property value="30.0"> ap/param/FW_P_LIM_MAX </property>
  <property value="-30.0"> ap/param/FW_P_LIM_MIN </property>
  <property value="0.1"> ap/param/FW_RR_P </property>
  <property value="0.3"> ap/param/FW_RR_I </property>
  <property value="0.2"> ap/param/FW_RR_IMAX </property>
  <property value="0.5"> ap/param/FW_RR_FF </property>
  <property value="0.08"> ap/param/FW_PR_P </property>
  <property value="0.1"> ap/param/FW_PR_I </property>
  <property value="0.4"> ap/param/FW_PR_IMAX </property>
  <property value="0.5"> ap/param/FW_PR_FF </property>
  <property value="0.05"> ap/param/FW_YR_P </property>
  <property value="0.0"> ap/param/FW_YR_I </property>
  <property value="0.2"> ap/param/FW_YR_IMAX </property>
  <property value="0.3"> ap/param/FW_YR_FF </property>
  <property value="0.0"> ap/param/FW_RLL_TO_YAW_FF </property>
  <property value="10.0"> ap/param/FW_AIRSPD_MIN </property>
  <property value="15.0"> ap/param/FW_AIRSPD_TRIM </property>
  <property value="20.0"> ap/param/FW_AIRSPD_MAX </property>
  <property value="0.0"> ap/param/FW_THR_MIN </property>
  <property value="1.0"> ap/param/FW_THR_MAX </property>
  <property value="0.0"> ap/param/TRIM_ROLL </property>
  <property value="0.18"> ap/param/TRIM_PITCH </property>
  <property value="0.0"> ap/param/TRIM_YAW </property>
  <property value="0.52"> ap/param/FW_DTRIM_P_VMIN </property>
  <property value="-0.19"> ap/param/FW_DTRIM_P_VMAX </property>

  <channel name="parameters" execute="ap/params-changed">
    <fcs_function name="ap/k/r-lim-rad">
      <function> <toradians> <p> ap/param/FW_R_LIM </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/p-lim-max-rad">
      <function> <toradians> <p> ap/param/FW_P_LIM_MAX </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/p-lim-min-rad">
      <function> <toradians> <p> ap/param/FW_P_LIM_MIN </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/r-rmax-rad_sec">
      <function> <toradians> <p> ap/param/FW_R_RMAX </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/p-rmax-pos-rad_sec">
      <function> <toradians> <p> ap/param/FW_P_RMAX_POS </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/p-rmax-neg-rad_sec">
      <function> <toradians> <p> ap/param/FW_P_RMAX_NEG </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/y-rmax-rad_sec">
      <function> <toradians> <p> ap/param/FW_Y_RMAX </p> </toradians> </function> </fcs_function>
    <fcs_function name="ap/k/scaler-v-min">
      <function> <product> <p> ap/param/FW_AIRSPD_MIN </p> <v> 0.5 </v> </product> </function> </fcs_function>
    <fcs_function name="ap/k/scaler-v-max">
      <function> <product> <p> ap/param/FW_AIRSPD_MAX </p> <v> 1.5 </v> </product> </function> </fcs_function>
    <fcs_function name="ap/k/dtrim-slope-low">
      <function>
        <quotient> <p> ap/param/FW_DTRIM_P_VMIN </p>
          <difference> <p> ap/param/FW_AIRSPD_TRIM </p> <p> ap/param/FW_AIRSPD_MIN </p> </difference>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="ap/k/dtrim-slope-high">
      <function>
        <quotient> <p> ap/param/FW_DTRIM_P_VMAX </p>
          <difference> <p> ap/param/FW_AIRSPD_MAX </p> <p> ap/param/FW_AIRSPD_TRIM </p> </difference>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="ap/k/done">
      <function> <v> 0 </v> </function>
      <output> ap/params-changed </output>
    </fcs_function>
  </channel>

  <channel name="fw_att_control" execute="ap/engaged">

    <!-- Airspeed and the PX4 airspeed scaler s = FW_AIRSPD_TRIM / clamp(V, MIN/2, 1.5 MAX). -->
    <fcs_function name="ap/airspeed-mps">
      <function> <product> <p> velocities/vt-fps </p> <v> 0.3048 </v> </product> </function>
    </fcs_function>
    <fcs_function name="ap/scaler">
      <function>
        <quotient> <p> ap/param/FW_AIRSPD_TRIM </p>
          <min> <max> <p> ap/airspeed-mps </p> <p> ap/k/scaler-v-min </p> </max>
                <p> ap/k/scaler-v-max </p> </min>
        </quotient>
      </function>
    </fcs_function>
    <fcs_function name="ap/scaler-sq">
      <function> <product> <p> ap/scaler </p> <p> ap/scaler </p> </product> </function>
    </fcs_function>

    <!-- Angle loops (ecl_roll/pitch_controller): setpoints limited by FW_R_LIM and
         FW_P_LIM_MIN / FW_P_LIM_MAX, Euler-rate setpoints (sp - angle) / TC limited. -->
    <fcs_function name="ap/pitch-rate-euler">
      <function>
        <min>
          <max>
            <quotient>
              <difference>
                <min> <max> <p> fcs/pitch-sp-rad </p> <p> ap/k/p-lim-min-rad </p> </max>
                      <p> ap/k/p-lim-max-rad </p> </min>
                <p> attitude/theta-rad </p>
              </difference>
              <p> ap/param/FW_P_TC </p>
            </quotient>
            <p> -ap/k/p-rmax-neg-rad_sec </p>
          </max>
          <p> ap/k/p-rmax-pos-rad_sec </p>
        </min>
      </function>
    </fcs_function>
    <!-- Turn coordination (ecl_yaw_controller): tan(clamp(roll, +-80 deg)) cos(pitch) g / V,
         V not below FW_AIRSPD_MIN. -->
    <fcs_function name="ap/yaw-rate-euler">
      <function>
        <quotient>
          <product>
            <tan>
              <min> <max> <p> attitude/phi-rad </p> <v> -1.3962634015954636 </v> </max>
                    <v> 1.3962634015954636 </v> </min>
            </tan>
            <cos> <p> attitude/theta-rad </p> </cos>
            <v> 9.80665 </v>
          </product>
          <max> <p> ap/airspeed-mps </p> <p> ap/param/FW_AIRSPD_MIN </p> </max>
        </quotient>
      </function>
    </fcs_function>

    <!-- Euler rates -> body rates (PX4 control_euler_rate Jacobian). -->
    <fcs_function name="ap/p-sp-rad_sec">
      <function>
        <difference>
          <!-- roll: (clamp(sp, +-FW_R_LIM) - roll) / FW_R_TC, limited to +-FW_R_RMAX -->
          <min>
            <max>
              <quotient>
                <difference>
                  <min> <max> <p> fcs/roll-sp-rad </p> <p> -ap/k/r-lim-rad </p> </max>
                        <p> ap/k/r-lim-rad </p> </min>
                  <p> attitude/phi-rad </p>
                </difference>
                <p> ap/param/FW_R_TC </p>
              </quotient>
              <p> -ap/k/r-rmax-rad_sec </p>
            </max>
            <p> ap/k/r-rmax-rad_sec </p>
          </min>
          <product> <sin> <p> attitude/theta-rad </p> </sin> <p> ap/yaw-rate-euler </p> </product>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="ap/q-sp-rad_sec">
      <function>
        <sum>
          <product> <cos> <p> attitude/phi-rad </p> </cos> <p> ap/pitch-rate-euler </p> </product>
          <product> <cos> <p> attitude/theta-rad </p> </cos> <sin> <p> attitude/phi-rad </p> </sin>
                    <p> ap/yaw-rate-euler </p> </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="ap/r-sp-rad_sec">
      <function>
        <min>
          <max>
            <difference>
              <product> <cos> <p> attitude/phi-rad </p> </cos> <cos> <p> attitude/theta-rad </p> </cos>
                        <p> ap/yaw-rate-euler </p> </product>
              <product> <sin> <p> attitude/phi-rad </p> </sin> <p> ap/pitch-rate-euler </p> </product>
            </difference>
            <p> -ap/k/y-rmax-rad_sec </p>
          </max>
          <p> ap/k/y-rmax-rad_sec </p>
        </min>
      </function>
    </fcs_function>
    <!-- Rate loops, one per axis: err = sp - rate;
         I = clamp(I + I_gain * gate(err dt s^2), +-IMAX), gate from the previous output;
         out = FF sp s + P err s^2 + I. -->
    <fcs_function name="ap/roll-rate-err">
      <function> <difference> <p> ap/p-sp-rad_sec </p> <p> velocities/p-rad_sec </p> </difference> </function>
    </fcs_function>
    <fcs_function name="ap/roll-rate-integ">
      <function>
        <min>
          <max>
            <sum>
              <p> ap/roll-rate-integ </p>
              <product>
                <p> ap/param/FW_RR_I </p>
                <ifthen>
                  <lt> <p> ap/roll-rate-out </p> <v> -1.0 </v> </lt>
                  <max> <v> 0.0 </v> <product> <p> ap/roll-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </max>
                  <ifthen>
                    <gt> <p> ap/roll-rate-out </p> <v> 1.0 </v> </gt>
                    <min> <v> 0.0 </v> <product> <p> ap/roll-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </min>
                    <product> <p> ap/roll-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product>
                  </ifthen>
                </ifthen>
              </product>
            </sum>
            <p> -ap/param/FW_RR_IMAX </p>
          </max>
          <p> ap/param/FW_RR_IMAX </p>
        </min>
      </function>
    </fcs_function>
    <fcs_function name="ap/roll-rate-out">
      <function>
        <sum>
          <product> <p> ap/p-sp-rad_sec </p> <p> ap/param/FW_RR_FF </p> <p> ap/scaler </p> </product>
          <product> <p> ap/roll-rate-err </p> <p> ap/param/FW_RR_P </p> <p> ap/scaler-sq </p> </product>
          <p> ap/roll-rate-integ </p>
        </sum>
      </function>
    </fcs_function>

    <fcs_function name="ap/pitch-rate-err">
      <function> <difference> <p> ap/q-sp-rad_sec </p> <p> velocities/q-rad_sec </p> </difference> </function>
    </fcs_function>
    <fcs_function name="ap/pitch-rate-integ">
      <function>
        <min>
          <max>
            <sum>
              <p> ap/pitch-rate-integ </p>
              <product>
                <p> ap/param/FW_PR_I </p>
                <ifthen>
                  <lt> <p> ap/pitch-rate-out </p> <v> -1.0 </v> </lt>
                  <max> <v> 0.0 </v> <product> <p> ap/pitch-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </max>
                  <ifthen>
                    <gt> <p> ap/pitch-rate-out </p> <v> 1.0 </v> </gt>
                    <min> <v> 0.0 </v> <product> <p> ap/pitch-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </min>
                    <product> <p> ap/pitch-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product>
                  </ifthen>
                </ifthen>
              </product>
            </sum>
            <p> -ap/param/FW_PR_IMAX </p>
          </max>
          <p> ap/param/FW_PR_IMAX </p>
        </min>
      </function>
    </fcs_function>
    <fcs_function name="ap/pitch-rate-out">
      <function>
        <sum>
          <product> <p> ap/q-sp-rad_sec </p> <p> ap/param/FW_PR_FF </p> <p> ap/scaler </p> </product>
          <product> <p> ap/pitch-rate-err </p> <p> ap/param/FW_PR_P </p> <p> ap/scaler-sq </p> </product>
          <p> ap/pitch-rate-integ </p>
        </sum>
      </function>
    </fcs_function>

    <fcs_function name="ap/yaw-rate-err">
      <function> <difference> <p> ap/r-sp-rad_sec </p> <p> velocities/r-rad_sec </p> </difference> </function>
    </fcs_function>
    <fcs_function name="ap/yaw-rate-integ">
      <function>
        <min>
          <max>
            <sum>
              <p> ap/yaw-rate-integ </p>
              <product>
                <p> ap/param/FW_YR_I </p>
                <ifthen>
                  <lt> <p> ap/yaw-rate-out </p> <v> -1.0 </v> </lt>
                  <max> <v> 0.0 </v> <product> <p> ap/yaw-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </max>
                  <ifthen>
                    <gt> <p> ap/yaw-rate-out </p> <v> 1.0 </v> </gt>
                    <min> <v> 0.0 </v> <product> <p> ap/yaw-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product> </min>
                    <product> <p> ap/yaw-rate-err </p> <p> simulation/dt </p> <p> ap/scaler-sq </p> </product>
                  </ifthen>
                </ifthen>
              </product>
            </sum>
            <p> -ap/param/FW_YR_IMAX </p>
          </max>
          <p> ap/param/FW_YR_IMAX </p>
        </min>
      </function>
    </fcs_function>
    <fcs_function name="ap/yaw-rate-out">
      <function>
        <sum>
          <product> <p> ap/r-sp-rad_sec </p> <p> ap/param/FW_YR_FF </p> <p> ap/scaler </p> </product>
          <product> <p> ap/yaw-rate-err </p> <p> ap/param/FW_YR_P </p> <p> ap/scaler-sq </p> </product>
          <p> ap/yaw-rate-integ </p>
        </sum>
      </function>
    </fcs_function>

    <!-- Airspeed-dependent pitch trim TRIM_PITCH + FW_DTRIM_P_VMIN / _VMAX (linear each side
         of FW_AIRSPD_TRIM, airspeed clamped to [FW_AIRSPD_MIN, FW_AIRSPD_MAX]). -->
    <fcs_function name="ap/airspeed-trim-clamped">
      <function>
        <min> <max> <p> ap/airspeed-mps </p> <p> ap/param/FW_AIRSPD_MIN </p> </max>
              <p> ap/param/FW_AIRSPD_MAX </p> </min>
      </function>
    </fcs_function>
    <!-- Trims, roll-to-yaw feed-forward, clamps; PX4 signs in ap/*-norm. -->
    <!-- The roll command (rate loop + TRIM_ROLL) is computed where it is used (aileron and
         roll-to-yaw feed-forward), the pitch trim inside the elevator command: a property
         between components costs more than the few operations it would save. -->
    <fcs_function name="ap/aileron-norm">
      <function> <sum> <p> ap/roll-rate-out </p> <p> ap/param/TRIM_ROLL </p> </sum> </function>
      <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      <output> fcs/aileron-cmd-norm </output>
    </fcs_function>
    <!-- Elevator in JSBSim's sign (+ trailing edge down = nose down): -(rate loop + pitch
         trim), clipped (the same values as clipping, then negating: the limits are +-1). -->
    <fcs_function name="ap/elevator-cmd-jsbsim">
      <function>
        <product>
          <v> -1.0 </v>
          <sum>
            <p> ap/pitch-rate-out </p>
            <sum>
              <p> ap/param/TRIM_PITCH </p>
              <product>
                <difference> <p> ap/param/FW_AIRSPD_TRIM </p> <p> ap/airspeed-trim-clamped </p> </difference>
                <ifthen>
                  <lt> <p> ap/airspeed-trim-clamped </p> <p> ap/param/FW_AIRSPD_TRIM </p> </lt>
                  <p> ap/k/dtrim-slope-low </p>
                  <p> -ap/k/dtrim-slope-high </p>
                </ifthen>
              </product>
            </sum>
          </sum>
        </product>
      </function>
      <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      <output> fcs/elevator-cmd-norm </output>
    </fcs_function>
    <fcs_function name="ap/rudder-norm">
      <function>
        <sum>
          <p> ap/yaw-rate-out </p>
          <p> ap/param/TRIM_YAW </p>
          <product>
            <p> ap/param/FW_RLL_TO_YAW_FF </p>
            <sum> <p> ap/roll-rate-out </p> <p> ap/param/TRIM_ROLL </p> </sum>
          </product>
        </sum>
      </function>
      <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      <output> fcs/rudder-cmd-norm </output>
    </fcs_function>
    <fcs_function name="ap/throttle-norm">
      <function>
        <min> <max> <p> fcs/throttle-sp </p> <p> ap/param/FW_THR_MIN </p> </max>
              <p> ap/param/FW_THR_MAX </p> </min>
      </function>
      <output> fcs/throttle-pos-norm </output>
    </fcs_function>

  </channel>
</system>
