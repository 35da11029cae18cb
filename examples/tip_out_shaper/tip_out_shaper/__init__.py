"""An example controller that rattle_sim's fixture tests: a tip-out shaper."""
