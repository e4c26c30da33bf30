/* shdda.h -- umbrella header of the shdda library (SH-body DDA toolkit).
 * See each header for units, array shapes and the SH convention
 * (shdda/basis.h). */
#ifndef SHDDA_H
#define SHDDA_H
#include "shdda/status.h"
#include "shdda/basis.h"
#include "shdda/shape.h"
#include "shdda/mass.h"
#include "shdda/io.h"
#include "shdda/genshape.h"
#endif
