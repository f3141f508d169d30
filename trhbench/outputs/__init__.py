"""The outputs layer: what is made of a run's records: tables (report), published results
(publish), plots, the meshcat viewer, and run-to-run comparison (compare)."""
