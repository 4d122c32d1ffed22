"""Recording a GCS run to MCAP (Recorder) and reading it back (read_recording)."""
