"""``python3 ros_probe.py TOPIC``: print one sensor_msgs/JointState's positions as JSON (exit 1
after 10 s without one). Run under the system Python with Debian's rospy."""

import json
import sys

import rospy
import sensor_msgs.msg

rospy.init_node("probe", anonymous=True)
try:
    m = rospy.wait_for_message(sys.argv[1], sensor_msgs.msg.JointState, timeout=10)
except rospy.ROSException as e:
    print(e, file=sys.stderr)
    sys.exit(1)
print(json.dumps(list(m.position)))
