"""cdam_control: LESO + AST-FONTSMC control of a cable-driven aerial manipulator."""
