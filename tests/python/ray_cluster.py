"""A real two-node Ray cluster on this host for the end-to-end test of
`maglev evaluate --ray`: Ray's own `ray.cluster_utils.Cluster`, a head node and
a second node joined to it, each with CPUS CPUs. Prints the head's address
(one line, HOST:PORT) once both nodes are up, then waits until its standard
input closes (or it is killed) and shuts the cluster down.

    python ray_cluster.py [CPUS]
"""

import sys

from ray.cluster_utils import Cluster


def main() -> int:
    cpus = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    node = {"num_cpus": cpus, "object_store_memory": 80 * 1024 * 1024, "include_dashboard": False}
    cluster = Cluster(initialize_head=True, head_node_args=node)
    try:
        cluster.add_node(**{k: v for k, v in node.items() if k != "include_dashboard"})
        cluster.wait_for_nodes()
        print(cluster.address, flush=True)
        sys.stdin.read()
    finally:
        cluster.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
