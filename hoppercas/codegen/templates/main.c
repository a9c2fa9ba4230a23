/* Sizes the paper's example (delta = @DELTA@ deg, Phi = @PHI@ deg on both walls, theta_W = @THETA_W@ deg,
   a = @A@) with @NAME@ (orders 0 ... @ORDER@) and prints W/R, the status and the detail of every order.
   Status codes: hoppercas.Status; detail codes: the fast path's (hoppercas.codegen.export.Detail); both
   tables are in hoppercas_sizing.h (written by hoppercas export). */
#include <stdio.h>
#include "hoppercas_sizing.h"

#define ORDER @ORDER@

static const char* status_name(int code) {
  switch (code) {
@STATUS_CASES@
    default: return "UNKNOWN";
  }
}

static const char* detail_name(int code) {
  switch (code) {
@DETAIL_CASES@
    default: return "UNKNOWN";
  }
}

static casadi_real w[@W_SIZE@];
static casadi_int iw[@IW_SIZE@];
static const casadi_real* arg[@ARG_SIZE@];
static casadi_real* res[@RES_SIZE@];

int main(void) {
  /* p = (delta, mu_insert, mu_hopper, theta_W, a): radians and coefficients */
  casadi_real p[5] = {@P@};
  /* status[0], detail[0]: orders 0 and 1; status[k - 1], detail[k - 1]: order k >= 2 */
  casadi_real status[ORDER], wr[ORDER + 1], r_star[ORDER + 1], r_wall[ORDER + 1], estimate[ORDER + 1],
      detail[ORDER];
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  @NAME@_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  if (sz_w > @W_SIZE@ || sz_iw > @IW_SIZE@ || sz_arg > @ARG_SIZE@ || sz_res > @RES_SIZE@) {
    fprintf(stderr, "work arrays too small\n");
    return 2;
  }
  arg[0] = p;
  res[0] = status; res[1] = wr; res[2] = r_star; res[3] = r_wall; res[4] = estimate; res[5] = detail;
  int mem = @NAME@_checkout();
  int flag = @NAME@(arg, res, iw, w, mem);
  @NAME@_release(mem);
  if (flag) {
    fprintf(stderr, "evaluation failed (%d)\n", flag);
    return 2;
  }
  for (int k = 0; k <= ORDER; ++k) {
    int i = k == 0 ? 0 : k - 1;
    printf("order%d status %d %s detail %d %s W/R %.17g estimate %.3g\n", k, (int)status[i],
           status_name((int)status[i]), (int)detail[i], detail_name((int)detail[i]), wr[k], estimate[k]);
  }
  return (int)status[0] == HOPPERCAS_STATUS_OK ? 0 : 1;
}
