<mujoco model="catheter_prbm">
  <compiler angle="radian" autolimits="true" />
  <option gravity="0.0 0.0 0.0" timestep="0.001" integrator="implicit" />
  <visual>
    <global offwidth="1280" offheight="960" />
  </visual>
  <custom>
    <text name="catheter_prbm" data="{&quot;generator&quot;: &quot;catheter-prbm 0.1.0&quot;, &quot;version&quot;: 2, &quot;joint_type&quot;: &quot;rotation-vector&quot;, &quot;torsion&quot;: true, &quot;link_lengths&quot;: [0.08061839789653572, 0.24518119652138118, 0.17284034536651852, 0.2647462859859866, 0.23661377422957797], &quot;stiffness&quot;: [4.734447965895178, 6.105673004950179, 3.999999876392979, 3.2539670146810544], &quot;length&quot;: 0.06, &quot;bending_stiffness&quot;: 5.908403121083371e-06, &quot;torsional_stiffness&quot;: 4.544925477756439e-06, &quot;joints&quot;: [{&quot;name&quot;: &quot;joint_1&quot;, &quot;type&quot;: &quot;ball&quot;, &quot;stiffness&quot;: 0.00046621711897169816, &quot;twist_stiffness&quot;: 0.0003586285530551524}, {&quot;name&quot;: &quot;joint_2&quot;, &quot;type&quot;: &quot;ball&quot;, &quot;stiffness&quot;: 0.0006012462906460354, &quot;twist_stiffness&quot;: 0.00046249714665079646}, {&quot;name&quot;: &quot;joint_3&quot;, &quot;type&quot;: &quot;ball&quot;, &quot;stiffness&quot;: 0.00039389352923355626, &quot;twist_stiffness&quot;: 0.0003029950224873509}, {&quot;name&quot;: &quot;joint_4&quot;, &quot;type&quot;: &quot;ball&quot;, &quot;stiffness&quot;: 0.000320429147757398, &quot;twist_stiffness&quot;: 0.0002464839598133831}], &quot;coils&quot;: [{&quot;name&quot;: &quot;coil1&quot;, &quot;body&quot;: &quot;coil1_coil&quot;, &quot;moment_per_ampere&quot;: [0.000144, 0.000144, 0.00011999999999999999], &quot;max_current&quot;: 0.3}, {&quot;name&quot;: &quot;coil2&quot;, &quot;body&quot;: &quot;coil2_coil&quot;, &quot;moment_per_ampere&quot;: [0.000144, 0.000144, 0.00011999999999999999], &quot;max_current&quot;: 0.3}], &quot;field&quot;: [-3.0, 0.0, 0.0], &quot;frame&quot;: &quot;z-up&quot;, &quot;world_from_package&quot;: [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], &quot;prefix&quot;: &quot;&quot;}" />
  </custom>
  <asset>
    <material name="tube" rgba="0.2 0.45 0.8 1" />
    <material name="coil" rgba="0.85 0.55 0.15 1" />
  </asset>
  <worldbody>
    <light name="light" pos="-0.03 0.0 0.06" dir="0 0 -1" directional="true" />
    <body name="link_0" pos="0.0 0.0 0.0" gravcomp="0" quat="0.7071067811865476 0.0 -0.7071067811865475 0.0">
      <inertial pos="0.0 0.0 0.0024185519368960713" mass="7.940019722155575e-07" diaginertia="1.6379647906425562e-12 1.6379647906425562e-12 1.7964294621376989e-13" />
      <geom name="link_0_tube" type="cylinder" fromto="0.0 0.0 0.0 0.0 0.0 0.0048371038737921425" size="0.0005" material="tube" contype="0" conaffinity="0" mass="0" />
      <body name="link_1" pos="0.0 0.0 0.0048371038737921425" gravcomp="0">
        <joint name="joint_1" type="ball" stiffness="0.00046621711897169816" damping="1e-05" armature="6.012462906460354e-10" />
        <inertial pos="0.0 0.0 0.007355435895641435" mass="2.414763362551419e-06" diaginertia="4.382136450914064e-11 4.382136450914064e-11 5.463402107772585e-13" />
        <geom name="link_1_tube" type="cylinder" fromto="0.0 0.0 0.0 0.0 0.0 0.01471087179128287" size="0.0005" material="tube" contype="0" conaffinity="0" mass="0" />
        <body name="link_2" pos="0.0 0.0 0.01471087179128287" gravcomp="0">
          <joint name="joint_2" type="ball" stiffness="0.0006012462906460354" damping="1e-05" armature="6.012462906460354e-10" />
          <inertial pos="0.0 0.0 0.0051852103609955555" mass="1.7022860622405273e-06" diaginertia="1.5448689453415558e-11 1.5448689453415558e-11 3.851422215819193e-13" />
          <geom name="link_2_tube" type="cylinder" fromto="0.0 0.0 0.0 0.0 0.0 0.010370420721991111" size="0.0005" material="tube" contype="0" conaffinity="0" mass="0" />
          <site name="coil1" pos="0.0 0.0 0.002952024334924988" size="0.0001" group="3" rgba="0.8 0.1 0.1 1" />
          <body name="coil1_coil" pos="0.0 0.0 0.002952024334924988">
            <inertial pos="0 0 0" mass="0.001" diaginertia="4.739583333333333e-10 4.739583333333333e-10 2.8125000000000004e-10" />
            <geom name="coil1_coil" type="cylinder" size="0.00075 0.001" material="coil" contype="0" conaffinity="0" mass="0" />
          </body>
          <body name="link_3" pos="0.0 0.0 0.010370420721991111" gravcomp="0">
            <joint name="joint_3" type="ball" stiffness="0.00039389352923355626" damping="1e-05" armature="6.012462906460354e-10" />
            <inertial pos="0.0 0.0 0.007942388579579598" mass="2.607457834617306e-06" diaginertia="5.512245072520488e-11 5.512245072520488e-11 5.899373350821655e-13" />
            <geom name="link_3_tube" type="cylinder" fromto="0.0 0.0 0.0 0.0 0.0 0.015884777159159195" size="0.0005" material="tube" contype="0" conaffinity="0" mass="0" />
            <site name="coil2" pos="0.0 0.0 0.0075816036129338765" size="0.0001" group="3" rgba="0.8 0.1 0.1 1" />
            <body name="coil2_coil" pos="0.0 0.0 0.0075816036129338765">
              <inertial pos="0 0 0" mass="0.001" diaginertia="4.739583333333333e-10 4.739583333333333e-10 2.8125000000000004e-10" />
              <geom name="coil2_coil" type="cylinder" size="0.00075 0.001" material="coil" contype="0" conaffinity="0" mass="0" />
            </body>
            <body name="link_4" pos="0.0 0.0 0.015884777159159195" gravcomp="0">
              <joint name="joint_4" type="ball" stiffness="0.000320429147757398" damping="1e-05" armature="6.012462906460354e-10" />
              <inertial pos="0.0 0.0 0.007098413226887338" mass="2.3303837373791903e-06" diaginertia="3.9404338476022556e-11 3.9404338476022556e-11 5.272493205820418e-13" />
              <geom name="link_4_tube" type="cylinder" fromto="0.0 0.0 0.0 0.0 0.0 0.014196826453774677" size="0.0005" material="tube" contype="0" conaffinity="0" mass="0" />
              <site name="tip" pos="0.0 0.0 0.01419682645377468" size="0.0001" group="3" rgba="0.8 0.1 0.1 1" />
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
