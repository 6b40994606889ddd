"""People in the loop: clips re-rendered for people, a label store, a web service, and the teacher that waits."""
