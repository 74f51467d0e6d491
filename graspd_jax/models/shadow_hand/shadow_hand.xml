<!--
  Shadow Hand E3M5 (right), floating wrist, primitive collision geometry.
  Written for graspd_jax from the numbers of the MuJoCo Menagerie model
  (shadow_hand/right_hand.xml, Apache-2.0, Shadow Robot Company / Google DeepMind).
  See README.md beside this file for the provenance of every number and every change.

  Root frame = Menagerie body rh_wrist. Fingers extend along +z, the palm faces -y.
  qpos = [wrist pos (3), wrist quat wxyz (4), 22 finger joints in file order].
  Collision bits: hand geoms contype=2 conaffinity=1, so hand-hand pairs never collide
  (2 & 1 == 0) while any geom with the default contype=1 collides with the hand.
-->
<mujoco model="graspd_shadow_hand_right">
  <compiler angle="radian" autolimits="true"/>

  <option integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="rh">
      <joint axis="1 0 0" damping="0.05" armature="0.0002" frictionloss="0.01"/>
      <geom contype="2" conaffinity="1" margin="0" gap="0" condim="3" friction="1 0.005 0.0001"
          solimp="0.5 0.99 0.0001" solref="0.005 1" group="3" rgba="0.2 0.2 0.2 1"/>
      <position kp="3" forcerange="-2 2" inheritrange="1"/>

      <default class="thbase">
        <joint axis="0 0 -1" range="-1.0472 1.0472"/>
        <position forcerange="-3 3"/>
      </default>
      <default class="thproximal">
        <joint range="0 1.22173"/>
      </default>
      <default class="thhub">
        <joint range="-0.20944 0.20944"/>
      </default>
      <default class="thmiddle">
        <joint axis="0 -1 0" range="-0.698132 0.698132"/>
      </default>
      <default class="thdistal">
        <joint range="-0.261799 1.5708"/>
      </default>
      <default class="metacarpal">
        <joint axis="0.573576 0 0.819152" range="0 0.785398"/>
      </default>
      <default class="knuckle">
        <joint axis="0 -1 0" range="-0.349066 0.349066"/>
      </default>
      <default class="proximal">
        <joint range="-0.261799 1.5708"/>
      </default>
      <default class="middle_distal">
        <joint range="0 1.5708"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="rh_wrist" childclass="rh">
      <freejoint name="rh_root"/>
      <inertial mass="0.1" pos="0 0 0.029" quat="0.5 0.5 0.5 0.5"
          diaginertia="6.4e-05 4.38e-05 3.5e-05"/>
      <!-- wrist axle (Menagerie cylinder r 0.0135, half-length 0.015 along y) -->
      <geom name="rh_wrist_axle" type="capsule" size="0.0135 0.0015"
          quat="0.499998 0.5 0.5 -0.500002"/>
      <!-- wrist side discs (Menagerie cylinders r 0.011, half-length 0.005 along x) -->
      <geom name="rh_wrist_disc_r" type="box" size="0.011 0.011 0.005" pos="-0.026 0 0.034"
          quat="1 0 1 0"/>
      <geom name="rh_wrist_disc_l" type="box" size="0.011 0.011 0.005" pos="0.031 0 0.034"
          quat="1 0 1 0"/>
      <geom name="rh_wrist_web_r" type="box" size="0.0135 0.009 0.005" pos="-0.021 0 0.011"
          quat="0.923879 0 0.382684 0"/>
      <geom name="rh_wrist_web_l" type="box" size="0.0135 0.009 0.005" pos="0.026 0 0.01"
          quat="0.923879 0 -0.382684 0"/>

      <!-- Menagerie rh_palm is hinged by rh_WRJ1; here it is rigid (WRJ2 = WRJ1 = 0). -->
      <body name="rh_palm" pos="0 0 0.034">
        <inertial mass="0.3" pos="0 0 0.035" quat="1 0 0 1"
            diaginertia="0.0005287 0.0003581 0.000191"/>
        <site name="grasp_site" pos="0 -0.035 0.09" group="4"/>
        <geom name="rh_palm_back" type="box" size="0.031 0.0035 0.049" pos="0.011 0.0085 0.038"/>
        <geom name="rh_palm_front" type="box" size="0.018 0.0085 0.049"
            pos="-0.002 -0.0035 0.038"/>
        <geom name="rh_palm_ff_pad" type="box" size="0.013 0.0085 0.005"
            pos="0.029 -0.0035 0.082"/>
        <geom name="rh_palm_ff_web" type="box" size="0.013 0.007 0.009" pos="0.0265 -0.001 0.07"
            quat="0.987241 0.0990545 0.0124467 0.124052"/>
        <geom name="rh_palm_th_base" type="box" size="0.0105 0.0135 0.012"
            pos="0.0315 -0.0085 0.001"/>
        <geom name="rh_palm_th_web" type="box" size="0.011 0.0025 0.015"
            pos="0.0125 -0.015 0.004" quat="0.971338 0 0 -0.237703"/>
        <geom name="rh_palm_top" type="box" size="0.009 0.012 0.002" pos="0.011 0 0.089"/>
        <geom name="rh_palm_lf_base" type="box" size="0.01 0.012 0.02" pos="-0.03 0 0.009"/>

        <body name="rh_ffknuckle" pos="0.033 0 0.095">
          <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5"
              diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
          <joint name="rh_FFJ4" class="knuckle"/>
          <geom name="rh_ffknuckle" type="sphere" size="0.009"/>
          <body name="rh_ffproximal">
            <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1"
                diaginertia="1e-05 9.8e-06 1.8e-06"/>
            <joint name="rh_FFJ3" class="proximal"/>
            <geom name="rh_ffproximal" type="capsule" size="0.009 0.02" pos="0 0 0.025"/>
            <body name="rh_ffmiddle" pos="0 0 0.045">
              <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1"
                  diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
              <joint name="rh_FFJ2" class="middle_distal"/>
              <geom name="rh_ffmiddle" type="capsule" size="0.009 0.0125" pos="0 0 0.0125"/>
              <body name="rh_ffdistal" pos="0 0 0.025">
                <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1"
                    diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
                <joint name="rh_FFJ1" class="middle_distal"/>
                <geom name="rh_ffdistal" type="capsule" size="0.0079" fromto="0 0 0.0126 0 0 0.0241"/>
              </body>
            </body>
          </body>
        </body>

        <body name="rh_mfknuckle" pos="0.011 0 0.099">
          <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5"
              diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
          <joint name="rh_MFJ4" class="knuckle"/>
          <geom name="rh_mfknuckle" type="sphere" size="0.009"/>
          <body name="rh_mfproximal">
            <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1"
                diaginertia="1e-05 9.8e-06 1.8e-06"/>
            <joint name="rh_MFJ3" class="proximal"/>
            <geom name="rh_mfproximal" type="capsule" size="0.009 0.02" pos="0 0 0.025"/>
            <body name="rh_mfmiddle" pos="0 0 0.045">
              <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1"
                  diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
              <joint name="rh_MFJ2" class="middle_distal"/>
              <geom name="rh_mfmiddle" type="capsule" size="0.009 0.0125" pos="0 0 0.0125"/>
              <body name="rh_mfdistal" pos="0 0 0.025">
                <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1"
                    diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
                <joint name="rh_MFJ1" class="middle_distal"/>
                <geom name="rh_mfdistal" type="capsule" size="0.0079" fromto="0 0 0.0126 0 0 0.0241"/>
              </body>
            </body>
          </body>
        </body>

        <body name="rh_rfknuckle" pos="-0.011 0 0.095">
          <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5"
              diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
          <joint name="rh_RFJ4" class="knuckle" axis="0 1 0"/>
          <geom name="rh_rfknuckle" type="sphere" size="0.009"/>
          <body name="rh_rfproximal">
            <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1"
                diaginertia="1e-05 9.8e-06 1.8e-06"/>
            <joint name="rh_RFJ3" class="proximal"/>
            <geom name="rh_rfproximal" type="capsule" size="0.009 0.02" pos="0 0 0.025"/>
            <body name="rh_rfmiddle" pos="0 0 0.045">
              <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1"
                  diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
              <joint name="rh_RFJ2" class="middle_distal"/>
              <geom name="rh_rfmiddle" type="capsule" size="0.009 0.0125" pos="0 0 0.0125"/>
              <body name="rh_rfdistal" pos="0 0 0.025">
                <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1"
                    diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
                <joint name="rh_RFJ1" class="middle_distal"/>
                <geom name="rh_rfdistal" type="capsule" size="0.0079" fromto="0 0 0.0126 0 0 0.0241"/>
              </body>
            </body>
          </body>
        </body>

        <body name="rh_lfmetacarpal" pos="-0.033 0 0.02071">
          <inertial mass="0.03" pos="0 0 0.04" quat="1 0 0 1"
              diaginertia="1.638e-05 1.45e-05 4.272e-06"/>
          <joint name="rh_LFJ5" class="metacarpal"/>
          <geom name="rh_lfmetacarpal" type="box" size="0.011 0.012 0.025" pos="0.002 0 0.033"/>
          <body name="rh_lfknuckle" pos="0 0 0.06579">
            <inertial mass="0.008" pos="0 0 0" quat="0.5 0.5 -0.5 0.5"
                diaginertia="3.2e-07 2.6e-07 2.6e-07"/>
            <joint name="rh_LFJ4" class="knuckle" axis="0 1 0"/>
            <geom name="rh_lfknuckle" type="sphere" size="0.009"/>
            <body name="rh_lfproximal">
              <inertial mass="0.03" pos="0 0 0.0225" quat="1 0 0 1"
                  diaginertia="1e-05 9.8e-06 1.8e-06"/>
              <joint name="rh_LFJ3" class="proximal"/>
              <geom name="rh_lfproximal" type="capsule" size="0.009 0.02" pos="0 0 0.025"/>
              <body name="rh_lfmiddle" pos="0 0 0.045">
                <inertial mass="0.017" pos="0 0 0.0125" quat="1 0 0 1"
                    diaginertia="2.7e-06 2.6e-06 8.7e-07"/>
                <joint name="rh_LFJ2" class="middle_distal"/>
                <geom name="rh_lfmiddle" type="capsule" size="0.009 0.0125" pos="0 0 0.0125"/>
                <body name="rh_lfdistal" pos="0 0 0.025">
                  <inertial mass="0.013" pos="0 0 0.0130769" quat="1 0 0 1"
                      diaginertia="1.28092e-06 1.12092e-06 5.3e-07"/>
                  <joint name="rh_LFJ1" class="middle_distal"/>
                  <geom name="rh_lfdistal" type="capsule" size="0.0079"
                      fromto="0 0 0.0126 0 0 0.0241"/>
                </body>
              </body>
            </body>
          </body>
        </body>

        <body name="rh_thbase" pos="0.034 -0.00858 0.029" quat="0.92388 0 0.382683 0">
          <inertial mass="0.01" pos="0 0 0" diaginertia="1.6e-07 1.6e-07 1.6e-07"/>
          <joint name="rh_THJ5" class="thbase"/>
          <geom name="rh_thbase" type="sphere" size="0.013"/>
          <body name="rh_thproximal">
            <inertial mass="0.04" pos="0 0 0.019" diaginertia="1.36e-05 1.36e-05 3.13e-06"/>
            <joint name="rh_THJ4" class="thproximal"/>
            <geom name="rh_thproximal" type="capsule" size="0.0105 0.009" pos="0 0 0.02"/>
            <body name="rh_thhub" pos="0 0 0.038">
              <inertial mass="0.005" pos="0 0 0" diaginertia="1e-06 1e-06 3e-07"/>
              <joint name="rh_THJ3" class="thhub"/>
              <geom name="rh_thhub" type="sphere" size="0.011"/>
              <body name="rh_thmiddle">
                <inertial mass="0.02" pos="0 0 0.016" diaginertia="5.1e-06 5.1e-06 1.21e-06"/>
                <joint name="rh_THJ2" class="thmiddle"/>
                <geom name="rh_thmiddle" type="capsule" size="0.009 0.009" pos="0 0 0.012"/>
                <geom name="rh_thmiddle_tip" type="sphere" size="0.01" pos="0 0 0.03"/>
                <body name="rh_thdistal" pos="0 0 0.032" quat="1 0 0 -1">
                  <inertial mass="0.017" pos="0 0 0.0145588" quat="1 0 0 1"
                      diaginertia="2.37794e-06 2.27794e-06 1e-06"/>
                  <joint name="rh_THJ1" class="thdistal"/>
                  <geom name="rh_thdistal" type="capsule" size="0.0097"
                      fromto="0 0 0.0130 0 0 0.0253"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- One position actuator per finger joint, in joint (qpos) order: ctrl[i] drives joint i. -->
  <actuator>
    <position name="rh_A_FFJ4" joint="rh_FFJ4" class="rh"/>
    <position name="rh_A_FFJ3" joint="rh_FFJ3" class="rh"/>
    <position name="rh_A_FFJ2" joint="rh_FFJ2" class="rh"/>
    <position name="rh_A_FFJ1" joint="rh_FFJ1" class="rh"/>
    <position name="rh_A_MFJ4" joint="rh_MFJ4" class="rh"/>
    <position name="rh_A_MFJ3" joint="rh_MFJ3" class="rh"/>
    <position name="rh_A_MFJ2" joint="rh_MFJ2" class="rh"/>
    <position name="rh_A_MFJ1" joint="rh_MFJ1" class="rh"/>
    <position name="rh_A_RFJ4" joint="rh_RFJ4" class="rh"/>
    <position name="rh_A_RFJ3" joint="rh_RFJ3" class="rh"/>
    <position name="rh_A_RFJ2" joint="rh_RFJ2" class="rh"/>
    <position name="rh_A_RFJ1" joint="rh_RFJ1" class="rh"/>
    <position name="rh_A_LFJ5" joint="rh_LFJ5" class="rh"/>
    <position name="rh_A_LFJ4" joint="rh_LFJ4" class="rh"/>
    <position name="rh_A_LFJ3" joint="rh_LFJ3" class="rh"/>
    <position name="rh_A_LFJ2" joint="rh_LFJ2" class="rh"/>
    <position name="rh_A_LFJ1" joint="rh_LFJ1" class="rh"/>
    <position name="rh_A_THJ5" joint="rh_THJ5" class="thbase"/>
    <position name="rh_A_THJ4" joint="rh_THJ4" class="rh"/>
    <position name="rh_A_THJ3" joint="rh_THJ3" class="rh"/>
    <position name="rh_A_THJ2" joint="rh_THJ2" class="rh"/>
    <position name="rh_A_THJ1" joint="rh_THJ1" class="rh"/>
  </actuator>
</mujoco>
