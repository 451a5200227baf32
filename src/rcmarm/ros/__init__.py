"""CRTK over ROS with the dVRK's topics (docs/ros.md).

* :mod:`rcmarm.ros.bags`: ROS bags in and out (ROS 1 ``.bag``, ROS 2 MCAP / SQLite), with the
  ``rosbags`` package; no ROS installation needed.
* :mod:`rcmarm.ros.bridge`: an :class:`rcmarm.Arm` served on a ROS 1 graph (``rcmarm ros``),
  with Debian's ``rospy``.
* :mod:`rcmarm.ros.topics`: the topic layout and the crtk_msgs definitions (no ROS import).

Nothing here is imported by ``import rcmarm``.
"""
