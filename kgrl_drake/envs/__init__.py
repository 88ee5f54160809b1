"""kgrl_drake.envs"""
