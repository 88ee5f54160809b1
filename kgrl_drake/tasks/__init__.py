"""kgrl_drake.tasks"""
