"""Placeholder: replaced below."""

from __future__ import annotations

import argparse


def add_ros_parser(sub) -> None:
    p = sub.add_parser("ros", help="serve arms on a ROS 1 graph with the dVRK's CRTK topics")
    p.set_defaults(func=run_ros)


def run_ros(args: argparse.Namespace) -> int:
    return 0
