"""The apps a lab PC runs: the ``fleet`` command (cli, entry), the live fleet
(live), the lockstep evaluator (eval), the viewer and plots (viz) and the benches (bench).
CONTRIBUTING.md: the floors and what each may import."""
