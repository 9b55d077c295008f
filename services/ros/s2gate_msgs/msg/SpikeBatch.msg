# A live job's spikes of the steps [step_start, step_end), one spike per index of the three
# arrays, ordered by (step, population, neuron) (s2gate).
# The wall clock when the batch was published.
std_msgs/Header header
# The batch's sequence number: 0, 1, 2, ... without gaps.
uint64 seq
# First step covered.
uint32 step_start
# End of the steps covered (exclusive).
uint32 step_end
# Each spike's step.
uint32[] steps
# Each spike's population, by its index in the job's network.
uint32[] populations
# Each spike's neuron within its population.
uint32[] neurons
