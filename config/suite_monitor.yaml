suite_monitor:
  ros__parameters:
    mode: replay
    bag: bags
    model_config: cpu
    summary_path: runs/launch/summary.yaml
    finish_grace_s: 3.0
