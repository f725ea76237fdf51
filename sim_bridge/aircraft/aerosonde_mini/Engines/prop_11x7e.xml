<?xml version="1.0"?>
<!--
  11x7 thin-electric fixed-pitch propeller (APC 11x7E class), diameter 0.2794 m.
  C_THRUST / C_POWER against advance ratio J = V / (n D): a smooth fit written for this project
  to the shape of the UIUC Propeller Data Site measurements for APC thin-electric propellers of
  pitch/diameter ~0.64 (Brandt and Selig, "Propeller Performance Data at Low Reynolds Numbers",
  AIAA 2011-1255): static CT 0.110, CP 0.055, zero thrust near J = 0.89, peak efficiency ~0.85
  near J = 0.6. It is representative, not a measurement of one propeller; no Reynolds-number
  (RPM) correction.
  Inertia: a 20 g blade pair as a uniform rod, (1/12) * 0.020 kg * (0.2794 m)^2 = 1.3e-4 kg m2.
-->
<propeller name="prop_11x7e">
  <ixx unit="KG*M2"> 1.3e-4 </ixx>
  <diameter unit="IN"> 11 </diameter>
  <numblades> 2 </numblades>
  <constspeed> 0 </constspeed>
  <table name="C_THRUST" type="internal">
    <tableData>
      0.0   0.110
      0.1   0.108
      0.2   0.104
      0.3   0.097
      0.4   0.087
      0.5   0.074
      0.6   0.058
      0.7   0.040
      0.8   0.020
      0.9  -0.002
      1.0  -0.025
      1.2  -0.070
    </tableData>
  </table>
  <table name="C_POWER" type="internal">
    <tableData>
      0.0   0.055
      0.1   0.055
      0.2   0.054
      0.3   0.053
      0.4   0.051
      0.5   0.047
      0.6   0.041
      0.7   0.034
      0.8   0.025
      0.9   0.014
      1.0   0.002
      1.2  -0.020
    </tableData>
  </table>
</propeller>
