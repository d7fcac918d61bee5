"""Comparisons at a measured operating point (`deltaftc tune`, `deltaftc compare`).

* `deltaftc.compare.response` -- closed-loop frequency responses measured on the MuJoCo plant:
  bandwidth, disturbance compliance, noise gain;
* `deltaftc.compare.tune` -- each controller family's gain scale solved for a measured bandwidth
  (the defaults in controllers/tuned.toml);
* `deltaftc.compare.fronts` -- effort-performance fronts over gain scales and their verdicts;
* `deltaftc.compare.report` -- compare.md and fronts.png.
"""

__all__ = ["fronts", "report", "response", "tune"]
