"""vista-mani: RoboTHOR-style language-guided navigation on ManiSkill3/SAPIEN."""

__version__ = "0.1.0"
