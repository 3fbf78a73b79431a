"""The Smart Pack dashboard (viser): draws the station and sends operator commands."""
