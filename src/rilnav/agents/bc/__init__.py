"""The behaviour-cloning family: BC (the paper's IL module) and DAgger, whose aggregation loop RIL uses too."""
