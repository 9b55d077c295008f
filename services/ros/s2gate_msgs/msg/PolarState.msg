# A live sequence generator's decoded state after a batch of its steps (s2gate).
# The wall clock when the state was decoded, in the bridge's frame.
std_msgs/Header header
# The job's step at the end of the batch.
uint32 step
# The active WTA node.
uint32 node
# Its angle, 2*pi*node/N, in radians.
float64 phi
# The radius: the readout's rate over the largest, in [0, 1].
float64 r
