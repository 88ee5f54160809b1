"""The BNC connector task (paper §IV-B), simulated in Drake."""
