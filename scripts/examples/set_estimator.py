"""Swap the running pose estimator through its parameter service (what `ros2 param set` does).

Usage: python scripts/examples/set_estimator.py NAME [--node /pose_estimator] [--timeout 10]
Exits 0 when the node accepted the new estimator, 1 when it rejected it (the reason is printed).
"""

import argparse
import sys

import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="posit, posit_refined, epnp or ekf")
    parser.add_argument("--node", default="/pose_estimator")
    parser.add_argument("--timeout", type=float, default=10.0)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("set_estimator")
    try:
        client = AsyncParameterClient(node, args.node)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f"no parameter service for {args.node}", file=sys.stderr)
            return 1
        future = client.set_parameters([Parameter("estimator", value=args.name)])
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
        if not future.done():
            print(f"{args.node} did not answer within {args.timeout} s", file=sys.stderr)
            return 1
        result = future.result().results[0]
        if not result.successful:
            print(f"rejected: {result.reason}", file=sys.stderr)
            return 1
        print(f"{args.node}: estimator = {args.name}")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
