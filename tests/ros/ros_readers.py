"""``python3 ros_readers.py stuck NS`` subscribes to an arm's state topics and never returns
from its callbacks (a subscriber that never reads, once its socket's buffer is full);
``python3 ros_readers.py count NS SECONDS`` prints how many measured_js arrived in SECONDS.
Run under the system Python with Debian's rospy."""

import sys
import time

import geometry_msgs.msg
import rospy
import sensor_msgs.msg

mode, ns = sys.argv[1], sys.argv[2]
rospy.init_node("reader", anonymous=True)
if mode == "stuck":
    def never(_):
        time.sleep(3600)

    for t, typ in (("measured_js", sensor_msgs.msg.JointState),
                   ("measured_cp", geometry_msgs.msg.PoseStamped),
                   ("setpoint_js", sensor_msgs.msg.JointState)):
        rospy.Subscriber(f"{ns}/{t}", typ, never, buff_size=1 << 16)
    print("stuck", flush=True)
    time.sleep(3600)
else:
    n = [0]
    rospy.Subscriber(f"{ns}/measured_js", sensor_msgs.msg.JointState,
                     lambda m: n.__setitem__(0, n[0] + 1))
    time.sleep(2.0)  # connected
    n0 = n[0]
    time.sleep(float(sys.argv[3]))
    print(n[0] - n0)
