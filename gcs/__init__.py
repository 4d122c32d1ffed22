"""The ground station: planning (formations, arrangement, conversion plans, bounds), the station
process and its launcher, the in-process batch simulator, recording, the experiments and the
`formation` command line. Imports `protocol` and `vehicle_sim`."""
