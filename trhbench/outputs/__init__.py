"""The outputs layer: what is made of a run's records: tables (report), published results
(publish), plots, the meshcat viewer, run-to-run comparison (compare), and records imported from
other simulators' CSV files (importer)."""
