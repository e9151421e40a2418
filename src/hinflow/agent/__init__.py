"""The deployable agent: planner + policy + query-point samplers + temporal ensemble, saved as safetensors."""
from hinflow.agent.agent import HinFlowAgent
from hinflow.agent.exploration import ExploringAgent, with_exploration

__all__ = ["HinFlowAgent", "ExploringAgent", "with_exploration"]
