"""``python3 malformed_pub.py TOPIC``: publish sensor_msgs/JointState-typed messages (the right
type name and MD5) whose bytes are not a JointState: a header, then a position array that
declares 2^30 elements and holds 3 bytes. Run under the system Python with Debian's rospy."""

import struct
import sys
import time

import rospy
import sensor_msgs.msg


class Malformed(sensor_msgs.msg.JointState):
    def serialize(self, buff):
        buff.write(struct.pack("<III", 0, 0, 0))  # seq, stamp
        buff.write(struct.pack("<I", 0))  # frame_id ""
        buff.write(struct.pack("<I", 0))  # name: []
        buff.write(struct.pack("<I", 1 << 30) + b"abc")  # position: 2^30 float64s, 3 bytes


rospy.init_node("malformed", anonymous=True)
pub = rospy.Publisher(sys.argv[1], Malformed, queue_size=1)
end = time.time() + 20
while pub.get_num_connections() == 0 and time.time() < end:
    time.sleep(0.05)
connected = pub.get_num_connections()
for _ in range(20):
    pub.publish(Malformed())
    time.sleep(0.05)
print("connected", connected, "after", pub.get_num_connections(), flush=True)
