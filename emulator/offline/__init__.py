"""The closed loop offline: sampled in simulated time, and continuous by a stiff solver."""
