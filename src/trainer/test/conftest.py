"""DDS isolation for tests that start real nodes: one domain per test session, loopback only."""
import os

os.environ["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 200)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
