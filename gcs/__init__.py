"""Ground station: formations, arrangement, conversion plans and the GCS process."""
