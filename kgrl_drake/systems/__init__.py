"""kgrl_drake.systems"""
