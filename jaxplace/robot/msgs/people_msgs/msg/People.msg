# The people a tracker sees at one time (people_msgs, wg-perception/people).
std_msgs/Header header
people_msgs/Person[] people
