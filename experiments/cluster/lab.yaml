# A Ray cluster of machines on a lab network (docs/cluster.md): ray up experiments/cluster/lab.yaml
cluster_name: twin-lab
provider:
  type: local
  head_ip: 10.0.0.10
  worker_ips: [10.0.0.11, 10.0.0.12, 10.0.0.13]
auth:
  ssh_user: lab
  ssh_private_key: ~/.ssh/id_ed25519
setup_commands:
  # the project on the shared filesystem, one checkout, the same venv path on every node
  - test -d /shared/venv || python3.11 -m venv /shared/venv
  - /shared/venv/bin/pip install torch==2.13.0 -e "/shared/baxter-twin[cluster]"
head_start_ray_commands:
  - ray stop
  - /shared/venv/bin/ray start --head --port=6379 --autoscaling-config=~/ray_bootstrapped_config.yaml
worker_start_ray_commands:
  - ray stop
  - /shared/venv/bin/ray start --address=$RAY_HEAD_IP:6379
