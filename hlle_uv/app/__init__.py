"""The application layer: one file's job, batches, gates and comparisons (no click)."""
