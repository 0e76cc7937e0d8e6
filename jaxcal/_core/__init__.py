"""The ground floor: errors, array helpers, compiled programs (`program`: the compile
discipline), precision policy, the jaxlib thread workaround, seeds, memory sizes and a user's
own code."""
