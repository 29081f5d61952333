# TPGP()'s own defaults: the configuration every tpgp command runs, chosen across the task
# families of `tpgp suite` (docs/benchmarks.md). Nothing is overridden here.
{}
