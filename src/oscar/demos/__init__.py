"""Short, self-contained demonstrations that write a table and a video."""
