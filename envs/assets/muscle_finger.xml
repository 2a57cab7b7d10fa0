<!-- A planar three-joint finger driven by seven Hill-type muscles (jose_gym).
     Joints: mcp, pip, dip (hinges about y). Muscles act through fixed tendons whose
     coefficients are constant moment arms (metres): single-joint flexors and extensors, two
     biarticular flexors and one intrinsic muscle that flexes the mcp and extends pip and dip.
     Seven muscles for three joints: an over-actuated body whose muscle-to-joint map has rank 3. -->
<mujoco model="jose_muscle_finger">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.004" armature="0.00002" limited="true"/>
    <geom type="capsule" size="0.008" rgba="0.85 0.7 0.6 1" density="1100" contype="0" conaffinity="0"/>
    <muscle ctrllimited="true" ctrlrange="0 1" force="3"/>
  </default>
  <worldbody>
    <light pos="0 -0.5 0.5" dir="0 1 -1"/>
    <geom name="palm" type="box" size="0.03 0.02 0.01" pos="-0.03 0 0" rgba="0.8 0.65 0.55 1"/>
    <body name="proximal" pos="0 0 0">
      <joint name="mcp" range="-0.4 1.6"/>
      <geom name="proximal" fromto="0 0 0 0.045 0 0"/>
      <body name="middle" pos="0.045 0 0">
        <joint name="pip" range="0 1.8"/>
        <geom name="middle" fromto="0 0 0 0.028 0 0"/>
        <body name="distal" pos="0.028 0 0">
          <joint name="dip" range="0 1.4"/>
          <geom name="distal" fromto="0 0 0 0.022 0 0"/>
          <site name="fingertip" pos="0.024 0 0" size="0.004" rgba="1 0.2 0.2 1"/>
        </body>
      </body>
    </body>
    <site name="target" pos="0.06 0 -0.04" size="0.005" rgba="0.2 0.9 0.2 0.6"/>
  </worldbody>
  <tendon>
    <!-- coef = -(flexion moment arm): a contracting muscle shortens its tendon -->
    <fixed name="flexor_mcp"><joint joint="mcp" coef="-0.01"/></fixed>
    <fixed name="extensor_mcp"><joint joint="mcp" coef="0.02"/></fixed>
    <fixed name="flexor_digitorum_superficialis"><joint joint="mcp" coef="-0.006"/><joint joint="pip" coef="-0.007"/></fixed>
    <fixed name="flexor_digitorum_profundus"><joint joint="mcp" coef="-0.005"/><joint joint="pip" coef="-0.005"/><joint joint="dip" coef="-0.007"/></fixed>
    <fixed name="extensor_digitorum"><joint joint="mcp" coef="0.009"/><joint joint="pip" coef="0.006"/><joint joint="dip" coef="0.003"/></fixed>
    <fixed name="interosseous"><joint joint="mcp" coef="-0.004"/><joint joint="pip" coef="0.003"/><joint joint="dip" coef="0.002"/></fixed>
    <fixed name="extensor_distal"><joint joint="pip" coef="0.003"/><joint joint="dip" coef="0.002"/></fixed>
  </tendon>
  <actuator>
    <muscle name="flexor_mcp" tendon="flexor_mcp"/>
    <muscle name="extensor_mcp" tendon="extensor_mcp"/>
    <muscle name="fds" tendon="flexor_digitorum_superficialis"/>
    <muscle name="fdp" tendon="flexor_digitorum_profundus"/>
    <muscle name="edc" tendon="extensor_digitorum"/>
    <muscle name="interosseous" tendon="interosseous"/>
    <muscle name="extensor_distal" tendon="extensor_distal"/>
  </actuator>
</mujoco>
