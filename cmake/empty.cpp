// Intentionally empty: lets a room library exist before its first source file.
