"""Landing-pad confirmation on C2, publishing LandingStatus."""
