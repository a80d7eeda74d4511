# The person tracks at one time (spencer_tracking_msgs).
std_msgs/Header header
spencer_tracking_msgs/TrackedPerson[] tracks
