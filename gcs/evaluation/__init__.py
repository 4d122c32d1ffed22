"""Evaluation: the in-process batch simulator, who senses whom, the phase reports and tallies,
and the lower bounds on the formation bias."""
