<?xml version="1.0" encoding="utf-8"?>
<!-- This URDF was automatically created by SolidWorks to URDF Exporter! Originally created by Stephen Brawner (brawner@gmail.com) 
     Commit Version: 1.6.0-4-g7f85cfe  Build Version: 1.6.7995.38578
     For more information, please see http://wiki.ros.org/sw_urdf_exporter -->
<!-- Arm V1.0 — synthetic model in the exporter's format, written by tools/make_arm_v1.py (do not edit by hand).
     RCM 0.4 m from p_car along the roll axis → see docs/arm_v1.md; instrument 45° from the roll axis at q = 0,
     pitch Joint7 −28.6° … +40.1°, wrist axes 9.1 mm apart (EndoWrist). -->
<robot
  name="arm_v1">
  <link
    name="base_link">
    <inertial>
      <origin
        xyz="0.0441176470588235 0 0.0529411764705882"
        rpy="0 0 0" />
      <mass
        value="12" />
      <inertia
        ixx="0.139002076124567"
        ixy="0"
        ixz="0.186851211072664"
        iyy="1.23741038062284"
        iyz="0"
        izz="1.12720830449827" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/base_link.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.298039215686275 0.298039215686275 0.298039215686275 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/base_link.STL" />
      </geometry>
    </collision>
  </link>
  <link
    name="Link1">
    <inertial>
      <origin
        xyz="0 -0.0401376146788991 0"
        rpy="0 0 0" />
      <mass
        value="3.5" />
      <inertia
        ixx="0.100212385934826"
        ixy="0"
        ixz="0"
        iyy="0.10120993883792"
        iyz="0"
        izz="0.00951100978803692" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link1.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link1.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint1"
    type="prismatic">
    <origin
      xyz="0.15 -2.7756E-17 -0.0825"
      rpy="1.5707963267949 0 0" />
    <parent
      link="base_link" />
    <child
      link="Link1" />
    <axis
      xyz="1 0 0" />
    <limit
      lower="-0.3"
      upper="0.3"
      effort="300"
      velocity="0.15" />
  </joint>
  <link
    name="Link2">
    <inertial>
      <origin
        xyz="0.0994163424124513 0 0.043579766536965"
        rpy="0 0 0" />
      <mass
        value="3" />
      <inertia
        ixx="0.0139887931687081"
        ixy="0"
        ixz="-0.0108622992021075"
        iyy="0.058223204079547"
        iyz="0"
        izz="0.0543332435956638" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link2.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link2.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint2"
    type="prismatic">
    <origin
      xyz="0 -0.125 0"
      rpy="-1.5707963267949 0 -1.5707963267949" />
    <parent
      link="Link1" />
    <child
      link="Link2" />
    <axis
      xyz="0 1 1E-17" />
    <limit
      lower="-0.3"
      upper="0.3"
      effort="300"
      velocity="0.15" />
  </joint>
  <link
    name="Link3">
    <inertial>
      <origin
        xyz="0.0150470691299493 0 0.0210750068693766"
        rpy="0 0 0" />
      <mass
        value="2.2" />
      <inertia
        ixx="0.00910310588120559"
        ixy="0"
        ixz="-0.00185776290407636"
        iyy="0.00840189689066097"
        iyz="0"
        izz="0.0050700108052593" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link3.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link3.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint3"
    type="prismatic">
    <origin
      xyz="0.0925 1.3878E-17 0.15"
      rpy="3.14159265358979 -1.5707963267949 0" />
    <parent
      link="Link2" />
    <child
      link="Link3" />
    <axis
      xyz="0 0 -1" />
    <limit
      lower="-0.2"
      upper="0.2"
      effort="400"
      velocity="0.1" />
  </joint>
  <link
    name="Link4">
    <inertial>
      <origin
        xyz="0 -5.55111512312578E-17 -0.0557415411807656"
        rpy="0 0 0" />
      <mass
        value="1.6" />
      <inertia
        ixx="0.00174497282341803"
        ixy="0"
        ixz="0"
        iyy="0.0032699452471307"
        iyz="3.85185988877447E-33"
        izz="0.00257622656015577" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link4.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="1 1 1 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link4.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint4"
    type="revolute">
    <origin
      xyz="0.06 0 0.12"
      rpy="3.14159265358979 0 1.5707963267949" />
    <parent
      link="Link3" />
    <child
      link="Link4" />
    <axis
      xyz="1.2246E-16 0 1" />
    <limit
      lower="-2.0944"
      upper="2.0944"
      effort="60"
      velocity="1" />
  </joint>
  <link
    name="Link5">
    <inertial>
      <origin
        xyz="0 0.0244236321847761 -3.87566606484515E-17"
        rpy="0 0 0" />
      <mass
        value="1.4" />
      <inertia
        ixx="0.00311150903211529"
        ixy="0"
        ixz="0"
        iyy="0.00155613829882627"
        iyz="-1.70306936909105E-18"
        izz="0.00368441967117631" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link5.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="1 1 1 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link5.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint5"
    type="revolute">
    <origin
      xyz="1E-17 0 -0.1"
      rpy="-0.785398163397448 0 0" />
    <parent
      link="Link4" />
    <child
      link="Link5" />
    <axis
      xyz="-1 0 0" />
    <limit
      lower="-0.5236"
      upper="0.5236"
      effort="80"
      velocity="1" />
  </joint>
  <link
    name="Link6">
    <inertial>
      <origin
        xyz="0.0418765968313277 1.52956765090925E-18 0.0011728730195798"
        rpy="0 0 0" />
      <mass
        value="1.2" />
      <inertia
        ixx="0.00117285548429383"
        ixy="1.3630414981652E-19"
        ixz="-2.55077407194033E-05"
        iyy="0.00127407609079364"
        iyz="5.00692561384531E-20"
        izz="0.00125672630522052" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link6.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="1 1 1 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link6.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint6"
    type="revolute">
    <origin
      xyz="0 0.1 0"
      rpy="-1.5707963267949 0 1.5707963267949" />
    <parent
      link="Link5" />
    <child
      link="Link6" />
    <axis
      xyz="-1 0 0" />
    <limit
      lower="-1.5708"
      upper="1.5708"
      effort="40"
      velocity="1.5" />
  </joint>
  <link
    name="Link7">
    <inertial>
      <origin
        xyz="0.15 0 -0.0475"
        rpy="0 0 0" />
      <mass
        value="0.8" />
      <inertia
        ixx="0.00012652570315082"
        ixy="0"
        ixz="1.27753205424719E-19"
        iyy="0.00941540870656818"
        iyz="0"
        izz="0.00945860107638566" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link7.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.250980392156863 0.43921568627451 0.709803921568627 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link7.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint7"
    type="revolute">
    <origin
      xyz="0.06 0 0"
      rpy="3.14159265358979 0 -2.35619449019234" />
    <parent
      link="Link6" />
    <child
      link="Link7" />
    <axis
      xyz="0 0 -1" />
    <limit
      lower="-0.5"
      upper="0.7"
      effort="40"
      velocity="1.5" />
  </joint>
  <link
    name="Link8">
    <inertial>
      <origin
        xyz="0.17 -4.29310870845939E-17 0.00250000000000002"
        rpy="0 0 0" />
      <mass
        value="0.9" />
      <inertia
        ixx="0.000141952639965549"
        ixy="5.71321553157783E-19"
        ixz="-9.1924073354235E-34"
        iyy="0.0135230651018818"
        iyz="8.51148827354028E-34"
        izz="0.0135712677418473" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link8.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.250980392156863 0.43921568627451 0.709803921568627 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link8.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint8"
    type="revolute">
    <origin
      xyz="0.3 0 -0.07"
      rpy="3.14159265358979 0 -2.35619449019234" />
    <parent
      link="Link7" />
    <child
      link="Link8" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-0.7"
      upper="0.5"
      effort="40"
      velocity="1.5" />
  </joint>
  <link
    name="Link9">
    <inertial>
      <origin
        xyz="-0.00458501998188332 -0.0156224700271748 -1.11022302462516E-16"
        rpy="0 0 0" />
      <mass
        value="1.3" />
      <inertia
        ixx="0.000272595414617099"
        ixy="3.71024876653576E-06"
        ixz="9.91853921359426E-33"
        iyy="0.0122873991334801"
        iyz="1.08333559371782E-33"
        izz="0.0123550682260638" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link9.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.250980392156863 0.43921568627451 0.709803921568627 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link9.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint9"
    type="revolute">
    <origin
      xyz="0.34 0 0"
      rpy="1.5707963267949 0 0.785398163397448" />
    <parent
      link="Link8" />
    <child
      link="Link9" />
    <axis
      xyz="0 1 0" />
    <limit
      lower="-0.5"
      upper="0.7"
      effort="40"
      velocity="1.5" />
  </joint>
  <link
    name="Link10">
    <inertial>
      <origin
        xyz="-1.11022302462516E-16 -0.0013 -0.0192000000000001"
        rpy="0 0 0" />
      <mass
        value="0.45" />
      <inertia
        ixx="0.0003906015"
        ixy="0"
        ixz="-4.43565740316685E-33"
        iyy="0.000374712"
        iyz="1.1232E-05"
        izz="0.0002798895" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link10.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.298039215686275 0.298039215686275 0.298039215686275 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link10.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint10"
    type="prismatic">
    <origin
      xyz="-0.025 -0.07 0"
      rpy="3.14159265358979 -1.5707963267949 0" />
    <parent
      link="Link9" />
    <child
      link="Link10" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-0.1"
      upper="0.15"
      effort="50"
      velocity="0.2" />
  </joint>
  <link
    name="Link11">
    <inertial>
      <origin
        xyz="1.11022302462516E-16 0 0.169127659574468"
        rpy="0 0 0" />
      <mass
        value="0.12" />
      <inertia
        ixx="0.00193447481032141"
        ixy="0"
        ixz="-5.2963073470649E-34"
        iyy="0.00193447481032141"
        iyz="0"
        izz="2.136510638298E-06" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link11.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.752941176470588 0.752941176470588 0.752941176470588 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link11.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint11"
    type="revolute">
    <origin
      xyz="-2.7756E-17 0 0.045"
      rpy="0 0 0" />
    <parent
      link="Link10" />
    <child
      link="Link11" />
    <axis
      xyz="0 0 1" />
    <limit
      lower="-4.5379"
      upper="4.5379"
      effort="0.5"
      velocity="3" />
  </joint>
  <link
    name="Link12">
    <inertial>
      <origin
        xyz="0 0.00213840790257591 0"
        rpy="0 0 0" />
      <mass
        value="0.004" />
      <inertia
        ixx="5.22261313528802E-08"
        ixy="0"
        ixz="0"
        iyy="2.73561015291292E-08"
        iyz="0"
        izz="5.53172227614133E-08" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link12.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.752941176470588 0.752941176470588 0.752941176470588 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link12.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint12"
    type="revolute">
    <origin
      xyz="0 0 0.4"
      rpy="1.5707963267949 0 1.5707963267949" />
    <parent
      link="Link11" />
    <child
      link="Link12" />
    <axis
      xyz="-1 0 0" />
    <limit
      lower="-1.3963"
      upper="1.3963"
      effort="0.5"
      velocity="3" />
  </joint>
  <link
    name="Link13">
    <inertial>
      <origin
        xyz="0.00221367688263263 0 -2.22044604925031E-16"
        rpy="0 0 0" />
      <mass
        value="0.003" />
      <inertia
        ixx="1.37911933100402E-08"
        ixy="0"
        ixz="1.16044802313176E-34"
        iyy="5.06982843450408E-08"
        iyz="0"
        izz="4.73684005971896E-08" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link13.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.752941176470588 0.752941176470588 0.752941176470588 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://arm_v1/meshes/Link13.STL" />
      </geometry>
    </collision>
  </link>
  <joint
    name="Joint13"
    type="revolute">
    <origin
      xyz="0 0.0091 0"
      rpy="3.14159265358979 0 1.5707963267949" />
    <parent
      link="Link12" />
    <child
      link="Link13" />
    <axis
      xyz="0 -1.2246E-16 -1" />
    <limit
      lower="-1.3963"
      upper="1.3963"
      effort="0.5"
      velocity="3" />
  </joint>
  <link
    name="rcm" />
  <joint
    name="rcm_joint"
    type="fixed">
    <origin
      xyz="0.4 0 0"
      rpy="-1.5707963267949 0 -0.785398163397448" />
    <parent
      link="Link6" />
    <child
      link="rcm" />
    <axis
      xyz="0 0 0" />
  </joint>
  <link
    name="tip" />
  <joint
    name="tip_joint"
    type="fixed">
    <origin
      xyz="0.0102 2.7756E-17 0"
      rpy="0 1.5707963267949 0" />
    <parent
      link="Link13" />
    <child
      link="tip" />
    <axis
      xyz="0 0 0" />
  </joint>
</robot>
