from hinflow.experts.maniskill_experts import EXPERTS, make_expert  # noqa: F401
