"""The paper's Table I protocol on the bench: strategies × seeds × the robot's estimator variants.

`trials` plans the runs and names their logs, `cause` says from a failed run's log why it failed
(check's explanations), `table` makes Table I per variant beside the paper's rows, and `run`
runs the trials in parallel (a process pool or a Dask cluster, as `regress` does), resuming a
directory whose complete logs are kept.
"""

from mboreplay.protocol.run import ProtocolResult, run_protocol
from mboreplay.protocol.trials import Trial, plan_trials

__all__ = ["ProtocolResult", "Trial", "plan_trials", "run_protocol"]
