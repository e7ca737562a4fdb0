"""What the bridge and vehicle sides share: the scenario model, errors, and topic/message conventions."""
