"""The run of baseline-window-gain-0.05/ (README.md): scripts/protocol_subset.py's loop on the plans of
`forceu compare --protocol P --set 'tasks=[5]'` (whose start directions differ from the full protocol's task-5
episodes): named ids, arms, into a sweep folder.

    PYTHONPATH=. python baseline_subset.py population ID,ID,... OUT POLICY [POLICY ...]
"""
import sys
import time

from scenarios.protocol import get_scenario
from scenarios.sweep.engine import DEFAULT_EPISODE_FN, Arm, EpisodeJob, execute, natural_controller
from scenarios.sweep.store import SweepStore

proto, ids, out, *policies = sys.argv[1:]
plans = [p for p in get_scenario(proto, tasks=[5]).expand() if p.episode_id in set(ids.split(","))]
arms = [Arm(p, natural_controller(p)) for p in policies]
store = SweepStore(out); store.lock()
try:
    done = store.done_keys()
    todo = [j for j in (EpisodeJob(a, p) for p in plans for a in arms) if j.key not in done]
    print(f"{len(plans)} plans, {len(todo)} to run", flush=True)
    t0 = time.process_time()
    for job in todo:
        record = execute(job, DEFAULT_EPISODE_FN)
        (store.write_error if "error" in record else store.write_record)(record)
        print(f"{job.key} start={job.plan.start_direction} success={record.get('success')} "
              f"steps={record.get('metrics', {}).get('timesteps')} cpu_total={time.process_time() - t0:.0f}s", flush=True)
finally:
    store.unlock()
