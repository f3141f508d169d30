"""The run layer: a scenario through one backend (simulate, Session), each case in its own process
(worker), many cases at once with their references cached (runner), the run directory's journal,
locks and resume (execution), and the records it holds (results)."""
