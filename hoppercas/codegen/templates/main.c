/* Sizes the paper's example (delta = @DELTA@ deg, Phi = @PHI@ deg on both walls, theta_W = @THETA_W@ deg,
   a = @A@) with hoppercas_fast_w_over_r and prints W/R and the status.
   Status codes: hoppercas.methods.fast.FAST_STATUS (written by hoppercas export). */
#include <stdio.h>
#include "hoppercas_sizing.h"

static const char* status_name(int code) {
  switch (code) {
@STATUS_CASES@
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
  casadi_real status, wr[2], r_star[2], r_wall[2], estimate[2];
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  hoppercas_fast_w_over_r_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  if (sz_w > @W_SIZE@ || sz_iw > @IW_SIZE@ || sz_arg > @ARG_SIZE@ || sz_res > @RES_SIZE@) {
    fprintf(stderr, "work arrays too small\n");
    return 2;
  }
  arg[0] = p;
  res[0] = &status; res[1] = wr; res[2] = r_star; res[3] = r_wall; res[4] = estimate;
  int mem = hoppercas_fast_w_over_r_checkout();
  int flag = hoppercas_fast_w_over_r(arg, res, iw, w, mem);
  hoppercas_fast_w_over_r_release(mem);
  if (flag) {
    fprintf(stderr, "evaluation failed (%d)\n", flag);
    return 2;
  }
  printf("status %d %s\n", (int)status, status_name((int)status));
  printf("W/R order0 %.17g\nW/R order1 %.17g\n", wr[0], wr[1]);
  printf("relative estimate %.3g %.3g\n", estimate[0], estimate[1]);
  return (int)status == 0 ? 0 : 1;
}
