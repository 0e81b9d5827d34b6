"""The team's design tools: gear ratio, race plan, the step-size study, the paper's figures
and the model-forms table."""
