float64 compute_time
float64 cost
int32 iterations
int32 horizon_length
int32[] complexity_schedule
float64[] element_times
