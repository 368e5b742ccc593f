/* Included by cortex-m-rt's link.x (feature `device`). A PAC would PROVIDE
   weak aliases of its interrupt handlers to DefaultHandler here; the ECU image
   defines its own `__INTERRUPTS` (src/target.rs), every entry DefaultHandler,
   so nothing is needed. */
