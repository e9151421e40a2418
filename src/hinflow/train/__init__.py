"""The training stages, each one loop readable top to bottom: the flow planner (`planner`), BC pretraining on
the demos (`pretrain`), the HinFlow online phase (`online`) and the Online VPT baseline (`online_vpt`)."""
