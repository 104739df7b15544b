"""apf-companion: companion-computer obstacle avoidance with the modified APF planner."""

__version__ = "0.1.0"
