# A tracked person (people_msgs, wg-perception/people): the tracker's name of the
# track, its position and velocity in the header's frame.
string name
geometry_msgs/Point position
geometry_msgs/Point velocity
float64 reliability
string[] tagnames
string[] tags
