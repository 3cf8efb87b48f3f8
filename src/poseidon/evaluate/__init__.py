"""Scores against labels (paper section 4): BOP metrics, the evaluate stage, the Table 2."""
