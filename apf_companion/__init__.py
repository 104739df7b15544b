"""apf-companion: companion-computer obstacle avoidance with the modified artificial potential field."""

__version__ = "0.1.0"
