# A Ray cluster on AWS (docs/cluster.md): ray up experiments/cluster/aws.yaml; ray attach ...; ray down ...
cluster_name: twin-aws
max_workers: 16
provider:
  type: aws
  region: eu-west-1
auth:
  ssh_user: ubuntu
available_node_types:
  head:
    node_config: {InstanceType: c6i.2xlarge, ImageId: ami-0abcdef1234567890}   # an Ubuntu 22.04 image of your region
    resources: {}
  workers:
    min_workers: 0
    max_workers: 16
    node_config: {InstanceType: c6i.8xlarge, ImageId: ami-0abcdef1234567890}   # 32 vCPUs: 32 workers
    resources: {}
head_node_type: head
file_mounts:
  /home/ubuntu/baxter-twin: .            # this checkout, copied to every node at one path
initialization_commands:
  # an EFS file system of the region, mounted at /shared on every node
  - sudo apt-get update && sudo apt-get install -y nfs-common python3.11-venv
  - sudo mkdir -p /shared && sudo mount -t nfs4 -o nfsvers=4.1 fs-0123456789abcdef0.efs.eu-west-1.amazonaws.com:/ /shared
setup_commands:
  - python3.11 -m venv ~/venv && ~/venv/bin/pip install torch==2.13.0 -e "~/baxter-twin[cluster]"
head_start_ray_commands:
  - ~/venv/bin/ray stop
  - ~/venv/bin/ray start --head --port=6379 --autoscaling-config=~/ray_bootstrapped_config.yaml
worker_start_ray_commands:
  - ~/venv/bin/ray stop
  - ~/venv/bin/ray start --address=$RAY_HEAD_IP:6379
