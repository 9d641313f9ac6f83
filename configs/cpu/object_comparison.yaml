_base_: base.yaml
env: {task: ObjectComparison}
