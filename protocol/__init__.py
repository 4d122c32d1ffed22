"""MAVLink 2 dialect and UDP link shared by the ground station and the simulated vehicles.

Import MAVLink only through ``protocol.mavlink`` (it forces MAVLink 2 before pymavlink loads).
"""
