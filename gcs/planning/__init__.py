"""The planning core: formations, arrangement, conversion plans, scenarios, orders, modes and
reading point files. Pure functions over numpy arrays; imports neither the station nor the
commands."""
