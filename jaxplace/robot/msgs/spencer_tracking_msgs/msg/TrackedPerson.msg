# One person track (spencer_tracking_msgs, spencer-project/spencer_people_tracking):
# pose and twist in the frame of the enclosing TrackedPersons' header. An unknown
# orientation has a large variance (e.g. 99999) in the pose covariance's yaw element.
uint64 track_id
bool is_occluded
bool is_matched
uint64 detection_id
builtin_interfaces/Duration age
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
