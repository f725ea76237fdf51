<?xml version="1.0"?>
<!--
  aerosonde_mini: a 2.5 kg, 2.0 m span electric fixed-wing UAV for evade (JSBSim 1.3.3).

  Source of the aerodynamic derivatives
    R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice", Princeton
    University Press, 2012, Appendix E.2 (Aerosonde UAV), using the revised coefficient set the
    authors publish with the book's supplement (uavbook.byu.edu, mavsim
    parameters/aerosonde_parameters.py): C_L_0 0.23, C_L_alpha 5.61, C_L_q 7.95,
    C_L_delta_e 0.13, C_D_0 0.043, C_m_0 0.0135, C_m_alpha -2.74, C_m_q -38.21,
    C_m_delta_e -0.99, C_Y_beta -0.98, C_Y_delta_a 0.075, C_Y_delta_r 0.19, C_ell_beta -0.13,
    C_ell_p -0.51, C_ell_r 0.25, C_ell_delta_a 0.17, C_ell_delta_r 0.0024, C_n_beta 0.073,
    C_n_p (see deviation 6), C_n_r -0.095, C_n_delta_a -0.011, C_n_delta_r -0.069, e 0.9.
    All are non-dimensional and used unchanged unless listed below.

  Deviations from the data set (each one deliberate)
    1. Size and mass: the Aerosonde is 13.5 kg, b 2.8956 m, c 0.18994 m, S 0.55 m2. This model
       is 2.5 kg, b 2.0 m, c 0.20 m, S 0.40 m2 (aspect ratio 10 instead of 15.2) so that it
       flies level from 10 to 20 m/s (wing loading 61 N/m2: C_L 0.99 at 10 m/s, 0.25 at
       20 m/s). The non-dimensional derivatives are kept as if geometry-independent; C_L_alpha
       is not reduced for the lower aspect ratio (lifting-line would give ~5.0 instead of 5.6).
    2. Inertia: Jx 0.22, Jy 0.15, Jz 0.36, Jxz 0.01 kg m2 from a component build-up (0.7 kg
       wing spread over 2 m span, 1.8 kg fuselage/battery/tail over 1.2 m). Scaling the
       Aerosonde's J by m*b^2 gives Jx 0.073, which is too low for a wing-heavy 2 m airframe and
       makes the roll subsidence mode (tau ~ 15 ms) needlessly stiff for the integrator.
    3. Lift curve: the book blends linear lift into a flat plate with a sigmoid at
       alpha0 0.47 rad (27 deg), giving an unrealistic C_Lmax near 2.8. Here C_L(alpha) is a
       table: linear with the book's C_L_0 and C_L_alpha up to 0.20 rad, C_Lmax 1.40 at
       0.22 rad (12.6 deg), a stall break to 0.95 by 0.40 rad, then flat-plate-like.
    4. Drag: C_D = C_D_0 + C_L^2 / (pi e AR) with the book's C_D_0 0.043 and e 0.9, tabulated
       against alpha, plus a separation-drag rise after the stall; the book's C_D_alpha,
       C_D_q and C_D_delta_e terms are dropped (small).
    5. Propulsion: the book's k_motor thrust model is replaced by JSBSim's brushless_dc_motor
       (Engines/motor_1000kv_3s.xml) and a fixed-pitch propeller table
       (Engines/prop_11x7e.xml), so thrust falls with airspeed as a real propeller's does.
    6. C_n_p: published copies of the revised set disagree on its sign (+0.069 and -0.069).
       -0.069 is used: the usual adverse yaw due to roll rate (C_n_p ~ -C_L/8).
    7. Sign convention of the rudder (not a value change): positive fcs/rudder-pos-rad yaws the
       nose right here, so C_Y_delta_r, C_ell_delta_r and C_n_delta_r appear with flipped sign.
       Aileron: positive rolls right (book convention). Elevator: positive is trailing edge down,
       nose down (book and JSBSim convention).
    8. Control-surface limits and servo rates (not in the data set): aileron +-25 deg,
       elevator +-30 deg, rudder +-25 deg, all rate-limited at 500 deg/s.

  Reference point: CG, aerodynamic reference point and visual reference point coincide, and the
  thrust line passes through the CG, so the book's moment coefficients apply about the CG.
  Inputs (JSBSim conventions): fcs/aileron-cmd-norm, fcs/elevator-cmd-norm,
  fcs/rudder-cmd-norm in [-1, 1]; fcs/throttle-cmd-norm in [0, 1]. With ap/engaged = 1 the
  PX4-like inner loops of Systems/px4_fw_att_control.xml write them instead, from
  fcs/roll-sp-rad, fcs/pitch-sp-rad and fcs/throttle-sp.
-->
<fdm_config name="aerosonde_mini" version="2.0" release="BETA">
  <fileheader>
    <author> evade project </author>
    <description> 2.5 kg electric fixed-wing UAV scaled from the Aerosonde data set of Beard and McLain (2012), Appendix E.2 </description>
    <reference refID="BeardMcLain2012" author="R. W. Beard, T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, Appendix E" date="2012"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.40 </wingarea>
    <wingspan unit="M"> 2.0 </wingspan>
    <chord unit="M"> 0.20 </chord>
    <htailarea unit="M2"> 0.06 </htailarea>
    <htailarm unit="M"> 0.70 </htailarm>
    <vtailarea unit="M2"> 0.03 </vtailarea>
    <vtailarm unit="M"> 0.70 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0.30 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0.30 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0.30 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.22 </ixx>
    <iyy unit="KG*M2"> 0.15 </iyy>
    <izz unit="KG*M2"> 0.36 </izz>
    <ixz unit="KG*M2"> 0.01 </ixz>
    <emptywt unit="KG"> 2.5 </emptywt>
    <location name="CG" unit="M"> <x> 0.30 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions/>

  <propulsion>
    <engine file="motor_1000kv_3s">
      <thruster file="prop_11x7e">
        <location unit="M"> <x> 0.0 </x> <y> 0 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <!-- PX4-like attitude/rate loops in C++ (Systems/px4_fw_att_control.xml); they run only while
       ap/engaged is 1 and then write the fcs/*-cmd-norm inputs of the servos below. JSBSim
       runs every <system> before the <flight_control>, so both act in the same frame. -->
  <system file="px4_fw_att_control"/>

  <flight_control name="FCS: servos">
    <channel name="servos">
      <actuator name="fcs/aileron-actuator">
        <input> fcs/aileron-cmd-norm </input>
        <rate_limit> 19.2 </rate_limit> <!-- normalised travel per s: 500 deg/s / 25 deg = 20, rounded down -->
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/aileron-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/aileron-pos-rad">
        <input> fcs/aileron-pos-norm </input>
        <gain> 0.43633 </gain> <!-- 25 deg -->
      </pure_gain>
      <actuator name="fcs/elevator-actuator">
        <input> fcs/elevator-cmd-norm </input>
        <rate_limit> 16.7 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/elevator-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/elevator-pos-rad">
        <input> fcs/elevator-pos-norm </input>
        <gain> 0.52360 </gain> <!-- 30 deg -->
      </pure_gain>
      <actuator name="fcs/rudder-actuator">
        <input> fcs/rudder-cmd-norm </input>
        <rate_limit> 19.2 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/rudder-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/rudder-pos-rad">
        <input> fcs/rudder-pos-norm </input>
        <gain> 0.43633 </gain> <!-- 25 deg -->
      </pure_gain>
    </channel>
  </flight_control>

  <aerodynamics>
    <axis name="LIFT">
      <function name="aero/force/lift_alpha">
        <description> C_L(alpha): book C_L_0 + C_L_alpha*alpha, with stall (deviation 3) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -1.571   0.000
              -0.600  -0.700
              -0.300  -0.750
              -0.200  -0.892
              -0.100  -0.331
               0.000   0.230
               0.100   0.791
               0.200   1.352
               0.220   1.400
               0.260   1.300
               0.300   1.100
               0.400   0.950
               0.600   0.950
               0.900   0.600
               1.571   0.000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/lift_q">
        <description> C_L_q = 7.95 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property>
          <value> 7.95 </value>
        </product>
      </function>
      <function name="aero/force/lift_de">
        <description> C_L_delta_e = 0.13 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property> <value> 0.13 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag_alpha">
        <description> C_D_0 0.043 + C_L^2/(pi 0.9 10) + separation drag (deviation 4) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -1.571   1.300
              -0.600   0.600
              -0.300   0.143
              -0.200   0.071
              -0.150   0.056
              -0.100   0.047
               0.000   0.045
               0.100   0.065
               0.200   0.108
               0.220   0.112
               0.260   0.133
               0.300   0.186
               0.400   0.325
               0.600   0.625
               0.900   1.000
               1.571   1.300
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/drag_beta">
        <description> sideslip drag, 0.3*beta^2 (small, keeps drag positive in slips) </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property> <property> aero/beta-rad </property>
          <value> 0.3 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description> C_Y = -0.98 beta + 0.075 da - 0.19 dr (rudder sign, deviation 7) </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <sum>
            <product> <property> aero/beta-rad </property> <value> -0.98 </value> </product>
            <product> <property> fcs/aileron-pos-rad </property> <value> 0.075 </value> </product>
            <product> <property> fcs/rudder-pos-rad </property> <value> -0.19 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description> C_ell = -0.13 beta - 0.51 p^ + 0.25 r^ + 0.17 da - 0.0024 dr </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <property> aero/beta-rad </property> <value> -0.13 </value> </product>
            <product> <property> aero/bi2vel </property>
                      <property> velocities/p-aero-rad_sec </property> <value> -0.51 </value> </product>
            <product> <property> aero/bi2vel </property>
                      <property> velocities/r-aero-rad_sec </property> <value> 0.25 </value> </product>
            <product> <property> fcs/aileron-pos-rad </property> <value> 0.17 </value> </product>
            <product> <property> fcs/rudder-pos-rad </property> <value> -0.0024 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description> C_m = 0.0135 - 2.74 alpha - 38.21 q^ - 0.99 de </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <sum>
            <value> 0.0135 </value>
            <product> <property> aero/alpha-rad </property> <value> -2.74 </value> </product>
            <product> <property> aero/ci2vel </property>
                      <property> velocities/q-aero-rad_sec </property> <value> -38.21 </value> </product>
            <product> <property> fcs/elevator-pos-rad </property> <value> -0.99 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description> C_n = 0.073 beta - 0.069 p^ - 0.095 r^ - 0.011 da + 0.069 dr </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <property> aero/beta-rad </property> <value> 0.073 </value> </product>
            <product> <property> aero/bi2vel </property>
                      <property> velocities/p-aero-rad_sec </property> <value> -0.069 </value> </product>
            <product> <property> aero/bi2vel </property>
                      <property> velocities/r-aero-rad_sec </property> <value> -0.095 </value> </product>
            <product> <property> fcs/aileron-pos-rad </property> <value> -0.011 </value> </product>
            <product> <property> fcs/rudder-pos-rad </property> <value> 0.069 </value> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
