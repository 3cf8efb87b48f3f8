"""What a survey brings: the dive format and its checks, the CAD models, the foundation models'
weights, and the DAG-time input functions of the rules."""
