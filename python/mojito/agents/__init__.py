"""Planning agents: MOJITO and NAVSIM's baselines behind one interface, the registry of trainable kinds, and
(`mojito.agents.navsim`, which needs NAVSIM installed) the adapter to NAVSIM's own agent scripts."""

from mojito.agents.base import DT, HORIZON, Planner, SensorsMasked, StatusIndex
from mojito.agents.baselines import ConstantVelocityAgent, EgoMLPConfig, EgoStatusMLP, constant_velocity_plan
from mojito.agents.registry import (AGENT_KINDS, DISPLAY_NAMES, agent_kind, build_config, build_model,
                                    config_from_dict, config_to_dict, load_checkpoint_model)

__all__ = ["AGENT_KINDS", "DISPLAY_NAMES", "DT", "HORIZON", "ConstantVelocityAgent", "EgoMLPConfig", "EgoStatusMLP",
           "Planner", "SensorsMasked", "StatusIndex", "agent_kind", "build_config", "build_model", "config_from_dict",
           "config_to_dict", "constant_velocity_plan", "load_checkpoint_model"]
