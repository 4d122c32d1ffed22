"""What one simulated vehicle is: the follower rule, its sensing and noise, its parameters, its
socket-free logic and the vehicle process. Imports only `protocol`."""
